"""Writes ramp.nod.xml, ramp.edg.xml and ramp.con.xml (plain XML for netconvert; run once).

A 3-lane motorway (lane width 3.2 m, 33.33 m/s): a straight, an on-ramp joining through a
250 m acceleration lane (it ends: merging vehicles must change lanes), a 550 m curve
(R ~ 1100 m), a priority junction with a side road, a straight, and an off-ramp leaving
lane 0 with a gentle diverge (R 800 m, then R 350 m) beside the through edge.
Ramp geometry continues the lane centre lines, as a real gore does (netconvert places the
lanes of an edge to the right of its given line: lane k of an n-lane edge is centred
(n - k - 0.5) * 3.2 m to the right).
"""

import numpy as np

W = 3.2


def path(start, heading_deg, pieces, step=5.0):
    """Polyline from ``start``: ('s', length) straights and ('a', radius (+ left), angle deg) arcs."""
    x, y = start
    h = np.deg2rad(heading_deg)
    pts = [(x, y)]
    for p in pieces:
        if p[0] == "s":
            n = max(int(p[1] // 20), 1)
            for _ in range(n):
                x += p[1] / n * np.cos(h)
                y += p[1] / n * np.sin(h)
                pts.append((x, y))
        else:
            R, ang = p[1], np.deg2rad(p[2])
            n = max(int(abs(R) * ang // step), 1)
            for _ in range(n):
                h0 = h
                h += np.sign(R) * ang / n
                c = 2 * abs(R) * np.sin(ang / n / 2)
                hm = 0.5 * (h0 + h)
                x += c * np.cos(hm)
                y += c * np.sin(hm)
                pts.append((x, y))
    return np.array(pts)


def fmt(pts):
    return " ".join(f"{x:.3f},{y:.3f}" for x, y in pts)


def main():
    ACC = 250.0
    n0, n1, n1a = (0.0, 0.0), (400.0, 0.0), (400.0 + ACC, 0.0)
    curve = path(n1a, 0.0, [("a", 1100.0, 28.65)], step=10.0)
    n2 = curve[-1]
    h2 = 28.65
    main2 = path(n2, h2, [("s", 600.0)])
    n3 = main2[-1]
    main3 = path(n3, h2, [("s", 600.0)])
    n4 = main3[-1]
    u = np.array([np.cos(np.deg2rad(h2)), np.sin(np.deg2rad(h2))])
    right = np.array([u[1], -u[0]])
    # off-ramp: its lane (centre 1.6 m right of its line) continues lane 0 of main2 (8.0 m right)
    off = path(tuple(n3 + 2 * W * right), h2, [("a", -800.0, 5.0), ("s", 40.0), ("a", -350.0, 18.0), ("s", 150.0)])
    r1 = off[-1]
    # on-ramp: ends parallel to and continuing lane 0 of the 4-lane acceleration edge (11.2 m right)
    back = path((n1[0], -3 * W), 180.0, [("a", 800.0, 5.0), ("s", 40.0), ("a", 350.0, 15.0), ("s", 150.0)])
    on = back[::-1]
    r0 = on[0]
    # side road: joins main2 lane 0 at n2 from the right at 60 degrees
    hs = np.deg2rad(h2 + 60.0)
    s0 = n2 - 300.0 * np.array([np.cos(hs), np.sin(hs)])
    nodes = {"n0": n0, "r0": r0, "n1": n1, "n1a": n1a, "n2": n2, "s0": s0, "n3": n3, "n4": n4, "r1": r1}
    with open("ramp.nod.xml", "w") as f:
        f.write('<?xml version="1.0" encoding="UTF-8"?>\n<nodes>\n')
        for k, (x, y) in nodes.items():
            f.write(f'    <node id="{k}" x="{x:.3f}" y="{y:.3f}" type="priority"/>\n')
        f.write("</nodes>\n")
    edges = [
        ("main0", "n0", "n1", 3, 33.33, 3, None),
        ("onramp", "r0", "n1", 1, 25.0, 1, on),
        ("accel", "n1", "n1a", 4, 33.33, 3, None),
        ("curve", "n1a", "n2", 3, 33.33, 3, curve),
        ("side", "s0", "n2", 1, 13.9, 1, None),
        ("main2", "n2", "n3", 3, 33.33, 3, None),
        ("main3", "n3", "n4", 3, 33.33, 3, None),
        ("offramp", "n3", "r1", 1, 25.0, 1, off),
    ]
    with open("ramp.edg.xml", "w") as f:
        f.write('<?xml version="1.0" encoding="UTF-8"?>\n<edges>\n')
        for e, a, b, nl, sp, pr, shape in edges:
            sh = f' shape="{fmt(shape)}"' if shape is not None else ""
            f.write(f'    <edge id="{e}" from="{a}" to="{b}" numLanes="{nl}" speed="{sp}" priority="{pr}" width="{W}"{sh}/>\n')
        f.write("</edges>\n")
    con = [("main0", "accel", k, k + 1) for k in range(3)] + [("onramp", "accel", 0, 0)]
    con += [("accel", "curve", k + 1, k) for k in range(3)]
    con += [("curve", "main2", k, k) for k in range(3)] + [("side", "main2", 0, 0)]
    con += [("main2", "main3", k, k) for k in range(3)] + [("main2", "offramp", 0, 0)]
    with open("ramp.con.xml", "w") as f:
        f.write('<?xml version="1.0" encoding="UTF-8"?>\n<connections>\n')
        for a, b, i, j in con:
            f.write(f'    <connection from="{a}" to="{b}" fromLane="{i}" toLane="{j}"/>\n')
        f.write("</connections>\n")


if __name__ == "__main__":
    main()
