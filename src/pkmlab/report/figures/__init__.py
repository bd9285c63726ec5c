"""The figures, grouped by what they draw:

- ``tracking``: positions against the reference and the tracking errors (Figs 8-9, 12-13, 15-16,
  18-19) and the K_ffc sweep;
- ``torques``: the motor torques (Figs 10, 14, 17, the 100 G run's envelopes);
- ``estimates``: velocity estimates, the estimator study, adaptive parameter estimates;
- ``modes``: the elastic robot's first-mode map;
- ``timing``: a real-time run's execution-time histogram;
- ``faults``: a run with injected faults;
- ``calibration``: a calibration's predicted-vs-paper scatter;
- ``animation``: the robot following its trajectory, a GIF (``figures/animation.gif`` of a run folder);
- ``sets``: which of these a run gets (by its robot, trajectory and controllers);
- ``style``: what they share (labels, styles, output formats, saving).

Every public name of these modules is also reachable from this package (``from pkmlab.report import
figures as F; F.joint_errors(...)``); the modules are imported on first use, so importing the
package does not load matplotlib.
"""

from __future__ import annotations

import importlib

SUBMODULES = ("style", "tracking", "torques", "estimates", "modes", "timing", "faults", "calibration", "sets", "animation")


def __getattr__(name: str):
    if name in SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    for sub in SUBMODULES:
        m = importlib.import_module(f"{__name__}.{sub}")
        if name in vars(m):  # names are unique across the modules; style's come first
            return vars(m)[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(SUBMODULES))
