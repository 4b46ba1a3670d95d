"""The per-ego table of the SUMO adapter: one row per NLK-steered vehicle, in fleet order.

Every per-ego column is declared once, in :data:`COLUMNS` (name, kind, value on attach);
:meth:`EgoTable.append` adds rows and :meth:`EgoTable.take` keeps rows, for all columns in one
place. Array columns are numpy arrays (the per-step code works on them whole); object columns
(ids, chains, lane ids) are Python lists.

Two lane sequences (:class:`~nlk.plugin.sumo.lanes.Chain`) belong to each ego: the *model
chain*, whose line the model drives on (``Fleet.line``), and the *SUMO chain*, which holds the
lane SUMO has the vehicle on. They are the same object except while a lane change has not
crossed the lane line yet (``model_chain[i] is sumo_chain[i]`` is the test for "crossed").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..vehicle import VehicleParams

#: A column's value on attach must be given to :meth:`EgoTable.append`.
REQUIRED = object()


@dataclass(frozen=True)
class Column:
    """One per-ego column: its name, its kind (a numpy dtype, or ``list`` for Python objects),
    its value in a new row when :meth:`EgoTable.append` is not given one, and what it holds."""

    name: str
    kind: object
    default: object
    doc: str


COLUMNS = (
    Column("ids", list, REQUIRED, "SUMO vehicle id"),
    Column("model_chain", list, REQUIRED, "lane sequence whose line the model drives on (Fleet.line)"),
    Column("sumo_chain", list, REQUIRED, "lane sequence holding the lane SUMO has the vehicle on"),
    Column("sumo_lane_id", list, REQUIRED, "SUMO lane id at the last read"),
    Column("speed_mps", float, REQUIRED, "SUMO speed over the current step (m/s)"),
    Column("front_to_cg_m", float, REQUIRED, "distance from the front bumper to the centre of gravity (m)"),
    Column("body_width_m", float, VehicleParams().width_m, "width of the body (m)"),
    Column("base_m", float, 0.0, "distance along the driven lane sequence of the model line's start (m)"),
    Column("model_lane_k", int, 0, "position in the model chain of the lane the centre of gravity is on"),
    Column("model_lane_from_m", float, -np.inf, "arc length where that lane starts on the model line (m)"),
    Column("model_lane_to_m", float, REQUIRED, "arc length where that lane ends on the model line (m)"),
    Column("sumo_lane_k", int, 0, "position in the SUMO chain of SUMO's lane"),
    Column("sumo_line", int, REQUIRED, "line of the SUMO chain"),
    Column("sumo_lane_start_m", float, REQUIRED, "arc length of SUMO's lane's start on that line (m)"),
    Column("sumo_lane_factor", float, REQUIRED, "length geometry factor of SUMO's lane (shape / lane length)"),
    Column("changing", bool, False, "a lane change is running"),
    Column("change_dir", int, 0, "direction of the last lane change started (+1 left, -1 right)"),
    Column("change_strategic", bool, False, "that lane change was strategic (the route needs it)"),
    Column("wish_after_s", float, REQUIRED, "SUMO time before which lane-change wishes are not read (s)"),
    Column("tactical_since_s", float, np.nan, "SUMO time a pending tactical wish began (s; NaN: none)"),
    Column("make_room_until_s", float, 0.0, "SUMO time until which a slow-down to make room runs (s)"),
    Column("written_offset_m", float, np.nan, "lateral offset last written to SUMO (m; NaN: write again)"),
    Column("beside_low_m", float, -np.inf, "lowest offset from SUMO's lane centre at which the body keeps its "
                                           "gap to the bodies beside, judged at the last glance and kept "
                                           "along its lane sequence (m; -inf: none)"),
    Column("beside_high_m", float, np.inf, "highest such offset (m; inf: none)"),
    Column("log_shift_x_m", float, 0.0, "what is added to the model's x to log it: the log keeps one frame "
                                        "through the jogs the model's pose moved by (m)"),
    Column("log_shift_y_m", float, 0.0, "the same for y (m)"),
    Column("beside_held_m", float, 0.0, "how far the placement moved the body SUMO has from the model's, to "
                                        "keep that gap (m)"),
)


class EgoTable:
    """The per-ego columns of :data:`COLUMNS` as attributes (``table.speed_mps``, ``table.ids``),
    each with one row per ego in fleet order; ``n`` is the number of rows."""

    __slots__ = tuple(c.name for c in COLUMNS) + ("n",)

    def __init__(self) -> None:
        for c in COLUMNS:
            setattr(self, c.name, [] if c.kind is list else np.zeros(0, c.kind))
        self.n = 0

    def append(self, k: int, **values) -> None:
        """Add ``k`` rows at the end: each column takes its entry of ``values`` (a sequence of
        ``k``, or one value for all) or its default. List columns are extended in place."""
        unknown = set(values) - set(self.__slots__)
        if unknown:
            raise TypeError(f"EgoTable.append: no column {sorted(unknown)}")
        for c in COLUMNS:
            v = values.get(c.name, c.default)
            if v is REQUIRED:
                raise TypeError(f"EgoTable.append: column {c.name!r} needs a value ({c.doc})")
            if c.kind is list:
                v = list(v)
                if len(v) != k:
                    raise ValueError(f"EgoTable.append: {len(v)} values for {k} rows in column {c.name!r}")
                getattr(self, c.name).extend(v)
                continue
            new = np.asarray(v, c.kind)
            if new.ndim == 0:
                new = np.full(k, new, c.kind)
            elif new.shape != (k,):
                raise ValueError(f"EgoTable.append: {new.shape[0]} values for {k} rows in column {c.name!r}")
            setattr(self, c.name, np.concatenate([getattr(self, c.name), new]))
        self.n += k

    def take(self, keep) -> None:
        """Keep only the rows ``keep`` (ascending row indices), in every column."""
        keep = np.asarray(keep, int)
        rows = keep.tolist()
        for c in COLUMNS:
            col = getattr(self, c.name)
            setattr(self, c.name, [col[i] for i in rows] if c.kind is list else col[keep])
        self.n = len(rows)
