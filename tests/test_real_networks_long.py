"""Acceptance runs of the corpus of real networks (issue 16), behind ``-m long``: every network
with its own demand and ego share 0.3, each built-in profile in turn, 10 minutes of simulated
time or the whole scenario, against the same scenario, seed and demand with SUMO alone (its
sub-lane model). Prints one table row per network and profile (the README table)."""

import numpy as np
import pytest

pytest.importorskip("libsumo")

from real_networks import GENTLE_SDLP_RATIO, drive, gentle_sdlp_rows, handbacks, table  # noqa: E402

from nlk.networks.corpus import game_dir, game_scenario, rural_road  # noqa: E402

from nlk.plugin.profiles import BUILTIN  # noqa: E402

DURATION_S = 600.0
NETWORKS = ("rural", "ramp", "A10KW")
#: Motorways, where the SDLP on gentle road is compared with the test highway's.
MOTORWAYS = ("ramp", "A10KW")


def _config(name, tmp_path):
    if name == "rural":
        return rural_road(tmp_path)
    if not (game_dir() / f"{name}.sumocfg").is_file():
        pytest.skip("the SUMO wheel ships no game scenarios")
    return game_scenario(name, tmp_path)


@pytest.mark.long
@pytest.mark.parametrize("name", NETWORKS)
def test_corpus_acceptance(tmp_path, name):
    cfg = _config(name, tmp_path)
    alone = drive(cfg, tmp_path / "sumo", DURATION_S, None)
    failures = []
    sdlp_cache = {}
    for profile in BUILTIN:
        res = drive(cfg, tmp_path / profile, DURATION_S, profile)
        t = table(res)
        hb = handbacks(res)
        n_hb = sum(hb.values())
        minutes = res.simulated_s / 60.0
        print(f"\n| {name} | {profile} | {res.egos} | {t.km.sum():.1f} | {t.departures.sum()} | "
              f"{t.lane_changes.sum()} | {np.nanmedian(t.sdlp_m):.3f} | {(t.start_dev_deg > 3).sum()} | "
              f"{n_hb} ({', '.join(f'{k} {v}' for k, v in sorted(hb.items()))}) | {res.teleports} / {alone.teleports} | "
              f"{res.emergency} / {alone.emergency} | {res.collisions} |")
        checks = {
            "collisions": res.collisions == 0,
            "departures": t.departures.sum() == 0,
            "start": bool((t.start_dev_deg <= 3.0).all()),
            "teleports": res.teleports <= alone.teleports + minutes / 10.0,
            "emergency": res.emergency <= alone.emergency + minutes / 10.0,
            "handbacks": n_hb <= 0.05 * max(res.egos, 1),
        }
        if name == "rural":
            checks["centre line"] = bool((t.min_left_gap_m > 0).all())
        if name in MOTORWAYS:
            rows = gentle_sdlp_rows(res, profile, sdlp_cache)
            for r in rows:
                print(f"  SDLP on gentle road | {name} | {profile} | {r['bin_mps'][0]:.0f}-{r['bin_mps'][1]:.0f} m/s | "
                      f"{r['windows']} windows | {r['sdlp_m']:.3f} m | test highway at {r['speed_mps']:.1f} m/s "
                      f"{r['highway_sdlp_m']:.3f} m | ratio {r['ratio']:.2f}")
            checks["kinks excite nothing"] = bool(rows) and all(r["ratio"] <= GENTLE_SDLP_RATIO for r in rows)
        failures += [f"{profile}: {k}" for k, ok in checks.items() if not ok]
    assert not failures, failures
