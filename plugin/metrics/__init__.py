"""Lane-keeping metrics (layer 2): what every part of NLK reports with.

- :mod:`.lateral`: SDLP, lateral speed and time to line crossing (one definition each);
- :mod:`.lane`: curve phases, inside offset, apex approach, swing, straights;
- :mod:`.reversals`: steering wheel reversal rates (SAE J2944).

Curves are :class:`nlk.plugin.curves.Curve` objects.
"""

from .lane import curve_metrics, curve_phase_masks, straight_mask, straight_metrics, summarize
from .lateral import (BODY_WIDTH_M, SDLP_WINDOW_S, TLC_CAP_S, lateral_speed_mps, sdlp, sdlp_windows,
                      time_to_line_crossing_s, window_sdlp)
from .reversals import LARGE, SMALL, reversal_count, reversal_rate

__all__ = ["curve_metrics", "curve_phase_masks", "straight_mask", "straight_metrics", "summarize", "sdlp",
           "sdlp_windows", "window_sdlp", "SDLP_WINDOW_S",
           "lateral_speed_mps", "time_to_line_crossing_s", "BODY_WIDTH_M", "TLC_CAP_S", "LARGE", "SMALL",
           "reversal_count", "reversal_rate"]
