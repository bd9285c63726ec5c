"""One entry for a closed-loop run: the compiled loop where one exists for these objects, else the
Python loop. The compiled loops (``simulate_par2``, ``simulate_delta``) run pkmlab's own plants
(rigid and elastic), with or without injected faults (a ``FaultyPlant`` around one of them), observers
and controllers, and give the Python loop's signals (tested); anything else, a user's controller or
plant for instance (or faults around a user's plant), runs in ``closed_loop.simulate``."""

from __future__ import annotations

from ..control.dual_mode import DualModeController
from ..control.dual_space import _DualSpaceBase
from ..control.pd import JointPD
from ..estimation import BackwardDifference, HighGainObserver
from ..estimation.cartesian import FKDifferentiator
from ..plant.delta_plant import DeltaFamilyPlant
from ..plant.elastic import ElasticDeltaPlant, ElasticPar2Plant
from ..plant.faults import FaultyPlant
from ..plant.par2_plant import Par2Plant
from .closed_loop import Log, simulate
from .delta_loop import simulate_delta
from .par2_loop import simulate_par2


def compiled_loop_for(plant, observer, controller):
    """The compiled loop that runs these objects, or None. A FaultyPlant is its inner plant's (the loops
    apply its faults)."""
    if isinstance(plant, FaultyPlant):
        plant = plant.inner
    if isinstance(plant, (Par2Plant, ElasticPar2Plant)) and isinstance(controller, (JointPD, DualModeController)) \
            and isinstance(observer, (HighGainObserver, BackwardDifference)):
        return simulate_par2
    if isinstance(plant, (DeltaFamilyPlant, ElasticDeltaPlant)) and isinstance(controller, _DualSpaceBase) \
            and isinstance(observer, FKDifferentiator):
        return simulate_delta
    return None


def run_closed_loop(plant, observer, controller, reference, supervisor=None, progress=None) -> Log:
    """``controller`` with ``observer`` on ``plant`` along ``reference``, through ``supervisor``
    (None: the plant's torque limit and the robot's joint limits): compiled where possible.
    ``progress(k, n)``: called as the Python loop runs (a compiled loop takes milliseconds and is not
    reported)."""
    loop = compiled_loop_for(plant, observer, controller)
    if loop is not None:
        return loop(plant, observer, controller, reference, supervisor=supervisor)
    return simulate(plant, observer, controller, reference, supervisor=supervisor, progress=progress)
