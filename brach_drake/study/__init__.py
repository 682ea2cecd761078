"""Design studies (paper Sec. VI-B): the paper's body-length and arm-mass studies at one scale and the
body-length study across arm lengths (:mod:`.scale`), all run by the generic resumable sweep
:func:`brach_drake.sweep.run_tasks` (re-exported here with its helpers).

At one scale, by job: the designs (:mod:`.designs`), one design's evaluation (:mod:`.evaluation`), the sweep
(:mod:`.design_sweep`), curves and summaries (:mod:`.curves`), the figures (:mod:`.plots`)."""

from ..sweep import (
    DamagedRecordWarning,
    ResultsLock,
    SerialExecutor,
    SweepLockedError,
    process_pool,
    read_results,
    run_tasks,
    write_json_atomic,
)
from .curves import *  # noqa: F403
from .curves import __all__ as _curves_all
from .design_sweep import *  # noqa: F403
from .design_sweep import __all__ as _design_sweep_all
from .designs import *  # noqa: F403
from .designs import __all__ as _designs_all
from .evaluation import *  # noqa: F403
from .evaluation import __all__ as _evaluation_all
from .plots import *  # noqa: F403
from .plots import __all__ as _plots_all
from .scale import *  # noqa: F403
from .scale import __all__ as _scale_all

__all__ = [
    *_designs_all, *_evaluation_all, *_design_sweep_all, *_curves_all, *_plots_all, *_scale_all,
    "DamagedRecordWarning", "ResultsLock", "SerialExecutor", "SweepLockedError",
    "process_pool", "read_results", "run_tasks", "write_json_atomic",
]
