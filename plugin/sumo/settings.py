"""The settings of the SUMO adapter, one frozen record shared by its parts."""

from __future__ import annotations

from dataclasses import dataclass

from ..constants import MODEL_DT_S
from .curve_speed import CURVE_ACCEL_MPS2


@dataclass(frozen=True)
class AdapterSettings:
    """How :class:`~nlk.plugin.sumo.controller.NLKController` steers (its parameters of the same
    names say what each does).

    Attributes
    ----------
    seed : int
        Run seed (each vehicle's noise stream depends only on (seed, id)).
    dt_s : float
        The model's step (s).
    ego_share : float
        Fraction of other departing vehicles steered too (0-1).
    use_params : bool
        Steer vehicles whose vehicle or vType has the ``nlk.profile`` parameter.
    lane_change_s, min_lane_change_s : float
        Usual and shortest duration of a lane change (s).
    intent_hz : float
        Glances at SUMO's lane-change wishes per ego and second (Hz).
    accept_headway_s : float
        Headway added to SUMO's secure gap in gap acceptance (s).
    lateral_tolerance_m : float
        Smallest change of the lateral offset written to SUMO (m; 0: every step).
    stop_speed_mps, resume_speed_mps : float
        Below the first an ego waits in the state it stopped in (its driver holds the wheel, its
        model is not stepped, no lane change starts); from the second a vehicle is taken (back)
        (m/s).
    curve_accel_mps2 : float
        Lateral acceleration (m/s^2) above which an ego is slowed for a curve ahead (0: off).
    """

    seed: int = 0
    dt_s: float = MODEL_DT_S
    ego_share: float = 0.0
    use_params: bool = True
    lane_change_s: float = 6.0
    min_lane_change_s: float = 3.0
    intent_hz: float = 4.0
    accept_headway_s: float = 0.0
    lateral_tolerance_m: float = 0.0
    stop_speed_mps: float = 0.5
    resume_speed_mps: float = 3.0
    curve_accel_mps2: float = CURVE_ACCEL_MPS2
