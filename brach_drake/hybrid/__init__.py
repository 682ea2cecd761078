"""Beyond the paper's single swing (``docs/beyond.md``): the free robot in flight (:mod:`.flight`), the
catch as a plastic impact (:mod:`.impact`), multi-phase planning with phase durations as decisions
(:mod:`.shooting`, its phase models :mod:`.phases`, solved by :mod:`brach_drake.multiphase`), ricochetal
brachiation across gaps beyond the arms' reach (:mod:`.ricochetal`, its energy-pumping first guess
:mod:`.pumping` and its library of solved leaps :mod:`.leap_library`), continuous brachiation without stops
(:mod:`.continuous`) and their simulation in the Drake ladder plant (:mod:`.simulate`)."""
