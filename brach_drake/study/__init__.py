"""Design studies (paper Sec. VI-B): the paper's body-length and arm-mass studies at one scale
(:mod:`.designs`) and the body-length study across arm lengths (:mod:`.scale`), all run by the generic
resumable sweep :func:`brach_drake.sweep.run_tasks` (re-exported here with its helpers)."""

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
from .designs import *  # noqa: F403
from .designs import __all__ as _designs_all
from .scale import *  # noqa: F403
from .scale import __all__ as _scale_all

__all__ = [
    *_designs_all, *_scale_all, "DamagedRecordWarning", "ResultsLock", "SerialExecutor", "SweepLockedError",
    "process_pool", "read_results", "run_tasks", "write_json_atomic",
]
