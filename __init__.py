"""NLK: naturalistic lane keeping for SUMO.

Parts:

- :mod:`nlk.plugin`: the driver-vehicle-road model core (pure numpy) and the SUMO adapter;
- :mod:`nlk.calibration`: driving logs, analysis and fitting of driver profiles;
- :mod:`nlk.networks`: SUMO networks, first of all the 23-section test highway;
- :mod:`nlk.tools`: the ``nlk`` command line.

Importing :mod:`nlk` has no side effects and imports no SUMO module.
"""

__version__ = "0.1.0"
