"""Networks the SUMO tests build at test time with real netconvert (shared by several test files)."""

import shutil
import subprocess
from pathlib import Path

from nlk.networks.build import netconvert_path

DATA = Path(__file__).parent / "data"


def ramp_network(out: Path) -> Path:
    """The 3-lane motorway with on-ramp, curve, side-road junction and off-ramp of
    ``tests/data/ramp`` (plain XML), netconverted into ``out``; returns its sumocfg."""
    for f in (DATA / "ramp").iterdir():
        if f.suffix in (".xml", ".sumocfg"):
            shutil.copy(f, out / f.name)
    subprocess.run([netconvert_path(), "-n", "ramp.nod.xml", "-e", "ramp.edg.xml", "-x", "ramp.con.xml",
                    "-o", "ramp.net.xml"], cwd=out, check=True, capture_output=True)
    return out / "ramp.sumocfg"


def plain_network(tmp: Path, stem: str, nodes: str, edges: str, routes: str, step_length_s=None) -> Path:
    """Write plain node/edge/route files (inner XML given) and a sumocfg with the sub-lane
    model (and ``step_length_s`` when given), run netconvert; returns the sumocfg."""
    (tmp / f"{stem}.nod.xml").write_text(f"<nodes>{nodes}</nodes>")
    (tmp / f"{stem}.edg.xml").write_text(f"<edges>{edges}</edges>")
    (tmp / f"{stem}.rou.xml").write_text(f"<routes>{routes}</routes>")
    step = f'<time><step-length value="{step_length_s}"/></time>' if step_length_s else ""
    (tmp / f"{stem}.sumocfg").write_text(
        f'<configuration><input><net-file value="{stem}.net.xml"/><route-files value="{stem}.rou.xml"/></input>'
        f'{step}<processing><lateral-resolution value="0.25"/></processing></configuration>')
    subprocess.run([netconvert_path(), "-n", f"{stem}.nod.xml", "-e", f"{stem}.edg.xml", "-o", f"{stem}.net.xml"],
                   cwd=tmp, check=True, capture_output=True)
    return tmp / f"{stem}.sumocfg"
