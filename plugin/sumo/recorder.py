"""100 Hz nlk-log/1 logs of SUMO egos, streamed with :class:`~nlk.plugin.logs.LogWriter`.

Columns are :data:`nlk.plugin.logs.LOG_COLUMNS` (the offline simulator's), so SUMO and
offline logs compare column by column. ``s_m`` is the distance along the driven lane
sequence; ``lane_index`` is the SUMO index of the lane being kept (it changes at a lane change,
when the driver starts steering across: the kept lane is then the target lane). One extra column,
``lane_change`` (:data:`LANE_CHANGE_COLUMN`), is 1 while a lane change runs (from its start, when
the driver starts steering across, to the end of the steering ramp), else 0; two more,
``left_room_m`` and ``right_room_m`` (:data:`ROOM_COLUMNS`), the drivable width beyond the kept
lane's left and right edge (the same-direction lane beside; 0 at a road edge or beside an
opposing lane). The lane-departure measures (:mod:`nlk.plugin.metrics.departures`) take the
lane-change spans and the room from them.
An ego handed back to SUMO and taken back later continues in a new file ``ID.2.csv``.
Positions (``x_m``, ``y_m`` and the reference point) are in SUMO's frame where the ego was taken
over; past a jog in SUMO's lane shapes (a ``jog`` event: SUMO moves the lanes after it sideways,
the lane markings run on) they stay in that frame, so the log's road runs on without the jog.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..logs import LOG_COLUMNS, LogWriter

_SNAP = ("t", "x", "y", "yaw", "v", "sw", "r", "beta", "line", "s", "base", "near", "far", "fd", "dstar", "lc",
         "shx", "shy")
#: The extra log column marking lane-change spans (1 while changing).
LANE_CHANGE_COLUMN = "lane_change"
#: The extra log columns of the drivable room beyond the kept lane's left and right edge (m).
ROOM_COLUMNS = ("left_room_m", "right_room_m")
#: The columns written: the nlk-log/1 columns, then the lane-change marks and the room.
COLUMNS = tuple(LOG_COLUMNS) + (LANE_CHANGE_COLUMN,) + ROOM_COLUMNS


def log_key(vid: str, k: int) -> str:
    """The name of vehicle ``vid``'s ``k``-th log (k = 1, 2, ...: each stretch NLK steered it,
    from an ``attach`` or ``retake``): ``ID`` for the first, ``ID.k`` after (``ID.k.csv``)."""
    return vid if k == 1 else f"{vid}.{k}"


class LogRecorder:
    """Record egos of an :class:`NLKController` into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Folder for ``<vehicle id>.csv`` (+ ``.meta.json``).
    ids : collection of str, optional
        Vehicles to record (default: every ego).
    meta : dict, optional
        Extra sidecar metadata (``speed_class_mph``, ``notes``...).
    keep : bool
        Also keep the logs in memory (``self.logs[id]`` lists of column dicts), for tests.
    """

    def __init__(self, out_dir, ids=None, meta=None, keep: bool = False) -> None:
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.ids = None if ids is None else set(ids)
        self.meta = dict(meta or {})
        self.keep = keep
        self.logs: dict = {}
        self.files: dict = {}
        self._writers: dict = {}
        self._parts: dict = {}
        self._buf: dict = {}
        self._rec: list = []      # recorded ids currently attached
        self._idx = None
        self._ver = None
        self._pending = 0         # snapshots collected since the last flush

    def _indices(self, ctrl):
        """Rows in the controller's per-ego table (``ctrl.table``) of the egos recorded."""
        ids = ctrl.table.ids
        if self._ver != (id(ids), len(ids), tuple(self._rec)):
            pos = {v: i for i, v in enumerate(ids)}
            self._rec = [v for v in self._rec if v in pos]
            self._idx = np.array([pos[v] for v in self._rec], int)
            self._ver = (id(ids), len(ids), tuple(self._rec))
        return self._idx

    def attached(self, ctrl, ids, t) -> None:
        for vid in ids:
            if self.ids is not None and vid not in self.ids:
                continue
            k = self._parts.get(vid, 0) + 1
            self._parts[vid] = k
            name = f"{log_key(vid, k)}.csv"
            i = ctrl.table.ids.index(vid)
            prof = ctrl.fleet.profiles[i]
            vp = ctrl.fleet.vehicle_params[i]
            meta = {"format": "nlk-log/1", "driver": f"NLK profile {prof.name} in SUMO (vehicle {vid})",
                    "source": "synthetic",
                    "vehicle": {"steering_ratio": vp.steering_ratio, "mass_kg": vp.mass_kg,
                                "yaw_inertia_kgm2": vp.yaw_inertia_kgm2, "cg_to_front_m": vp.cg_to_front_m,
                                "cg_to_rear_m": vp.cg_to_rear_m,
                                "cornering_stiffness_front_npr": vp.cornering_stiffness_front_npr,
                                "cornering_stiffness_rear_npr": vp.cornering_stiffness_rear_npr,
                                "width_m": vp.width_m, "length_m": vp.length_m},
                    **self.meta}
            self._writers[vid] = LogWriter(self.out / name, COLUMNS, meta=meta)
            self.files.setdefault(vid, []).append(self.out / name)
            self._buf[vid] = []
            self._rec.append(vid)
            self._ver = None
        self.collect(ctrl, t, only=ids)

    def collect(self, ctrl, t, only=None) -> None:
        idx = self._indices(ctrl)
        if not len(idx):
            return
        f, tab = ctrl.fleet, ctrl.table
        veh, a = f.vehicle, f.angles
        snap = np.empty((len(_SNAP), len(idx)))
        snap[0] = t
        snap[1], snap[2], snap[3] = veh.x_m[idx], veh.y_m[idx], veh.yaw_rad[idx]
        snap[4], snap[5] = tab.speed_mps[idx], f.steering_wheel_deg[idx]
        snap[6], snap[7] = veh.yaw_rate_radps[idx], veh.beta_rad[idx]
        snap[8], snap[9], snap[10] = f.line[idx], f.s_m[idx], tab.base_m[idx]
        snap[11], snap[12], snap[13] = a.near_rad[idx], a.far_rad[idx], a.far_distance_m[idx]
        snap[14] = f.desired_offset_m[idx]
        snap[15] = tab.changing[idx]
        snap[16], snap[17] = tab.log_shift_x_m[idx], tab.log_shift_y_m[idx]
        for k, vid in enumerate(self._rec):
            if only is not None and vid not in only:
                continue
            self._buf[vid].append(snap[:, k])
        self._pending += 1
        if self._pending >= 200:
            self.flush(ctrl)

    def flush(self, ctrl, ids=None) -> None:
        self._pending = 0
        for vid in list(self._buf) if ids is None else ids:
            rows = self._buf.get(vid)
            if not rows:
                continue
            self._buf[vid] = []
            b = np.array(rows).T
            b = b[:, np.isfinite(b).all(axis=0)]     # a faulty model state is not logged
            if not b.shape[1]:
                continue
            block = self._block(ctrl, dict(zip(_SNAP, b)))
            self._writers[vid].append(block)
            if self.keep:
                self.logs.setdefault(vid, []).append(block)

    def _block(self, ctrl, b) -> dict:
        lines = ctrl.lines
        line = b["line"].astype(int)
        s, d = lines.project(line, b["x"], b["y"], s_hint=b["s"], window_m=12.0)
        xr, yr = lines.point_at(line, s)
        h = lines.heading_at(line, s)
        rel = (b["yaw"] - h + np.pi) % (2 * np.pi) - np.pi
        lane_index = np.zeros(len(s), int)
        left, right = np.zeros(len(s)), np.zeros(len(s))
        for lid in np.unique(line):
            ch = ctrl.net.by_line.get(int(lid))
            m = line == lid
            g = lines.grid(int(lid))
            left[m], right[m] = g["left_clearance_m"], g["right_clearance_m"]
            if ch is not None:
                j = np.clip(np.searchsorted(ch.starts, s[m], side="right") - 1, 0, len(ch.lanes) - 1)
                lane_index[m] = np.array([ctrl.net.lane(ch.lanes[k]).index for k in j])
        # (one frame through the log: past a jog SUMO's lanes are shifted, the road is not)
        sx, sy = b["shx"], b["shy"]
        return {"time_s": np.round(b["t"], 9), "x_m": b["x"] + sx, "y_m": b["y"] + sy, "x_ref_m": xr + sx,
                "y_ref_m": yr + sy,
                "yaw_rad": b["yaw"], "speed_mps": b["v"], "steering_wheel_deg": b["sw"],
                "yaw_rate_radps": b["r"], "relative_yaw_rad": rel, "lane_width_m": lines.width_at(line, s),
                "lane_index": lane_index, "s_m": b["base"] + s, "lateral_offset_m": d,
                "desired_offset_m": b["dstar"], "near_angle_rad": b["near"], "far_angle_rad": b["far"],
                "far_distance_m": b["fd"], "sideslip_rad": b["beta"],
                LANE_CHANGE_COLUMN: b["lc"].astype(int), ROOM_COLUMNS[0]: left, ROOM_COLUMNS[1]: right}

    def detached(self, ctrl, ids) -> None:
        for vid in ids:
            if vid in self._writers:
                self.flush(ctrl, [vid])
                self._writers.pop(vid).close()
                self._buf.pop(vid, None)
                if vid in self._rec:
                    self._rec.remove(vid)
                self._ver = None

    def close(self, ctrl=None) -> None:
        for vid in list(self._writers):
            if ctrl is not None:
                self.flush(ctrl, [vid])
            self._writers.pop(vid).close()

    def frames(self):
        """Kept logs as DataFrames, by vehicle id (``keep=True``)."""
        import pandas as pd
        return {vid: pd.concat([pd.DataFrame(b) for b in blocks], ignore_index=True)
                for vid, blocks in self.logs.items()}
