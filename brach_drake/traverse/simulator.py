"""Simulating a ladder with grippers: the hold switching, and the :class:`TraverseSimulator` object.

The plant's hold constraints and its root are part of the plant's context (a parameter and the
:class:`~brach_drake.traverse.plant.LadderInterface`'s state); nothing inside a diagram may write another
system's context (Drake issue 20571). So the grippers' update that changes their ``holds`` returns
``ReachedTermination``, and :meth:`LadderSimulator.advance_to` - a loop a caller cannot get wrong - applies
the holds read from the grippers' context to the plant's context and resumes, until the requested time:

* the plant is re-rooted at the holding hand (``LadderPlant.set_root()``) when only one hand holds (at
  a release: the hand that still holds, at rest on its bar; see ``_root_for()``);
* the constraints are set to the holds (``LadderPlant.set_holds()``).

Nothing is kept in Python between calls: the applied holds and the root are read from the context each
time, so a reset or copied context stays correct. A plain ``Simulator.AdvanceTo`` on the diagram stops at
the first hold change with the reason :data:`~brach_drake.traverse.gripper.HOLDS_CHANGED`, never silently
without the switch.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.all import Simulator

from ..params import Ladder, RobotParams, check_positive, check_real
from .diagram import TraverseOptions, build_traverse_diagram
from .gripper import HOLDS_CHANGED, Grippers
from .plans import plan_ladder
from .plant import LEFT, RIGHT, ROOT_HOLD_TOLERANCE_M, LadderPlant
from .results import TraverseResult, collect_result
from .sequencer import Phase

__all__ = ["LadderSimulator", "TraverseSimulator", "simulate_traverse"]


def _root_for(ladder_plant: LadderPlant, root_context, wanted: tuple[int, int]) -> int:
    """The hand the plant should be rooted at for the holds ``wanted``.

    The one holding hand, if it is on its bar's axis (then the exact lock holds it); while both or none
    hold, the current root. A hand that must hold off the axis (closing straight onto a bar with the other
    hand free) becomes the tip, whose constraint draws it in. (A catch engages as the tip's constraint, an
    impact that SAP resolves; the hand becomes the root when the other lets go, by then on its bar.)
    """
    root = ladder_plant.root(root_context)
    holding = [h for h in (LEFT, RIGHT) if wanted[h] >= 0]
    preferred = holding[0] if len(holding) == 1 else root
    if wanted[preferred] >= 0 and ladder_plant.gap_to_bar(root_context, preferred, wanted[preferred]) > (
        ROOT_HOLD_TOLERANCE_M
    ):
        return 1 - preferred
    return preferred


class LadderSimulator:
    """A Drake Simulator of a diagram with a ladder plant and grippers whose ``advance_to`` keeps the
    plant's holds and root equal to the grippers' holds (module docstring)."""

    def __init__(self, diagram, ladder_plant: LadderPlant, grippers: Grippers, on_reroot=None):
        """``on_reroot(root_context, root)``: called after the plant was re-rooted (the traverse's fused
        core relabels its actuation there)."""
        self.diagram, self.ladder_plant, self.grippers = diagram, ladder_plant, grippers
        self._on_reroot = on_reroot
        self._simulator = Simulator(diagram)
        self._initialized = False

    @property
    def context(self):
        """The diagram's root context (mutable: changes before the next :meth:`advance_to` are honoured)."""
        return self._simulator.get_mutable_context()

    @property
    def time_s(self) -> float:
        return self.context.get_time()

    def wanted_holds(self) -> tuple[int, int]:
        """The grippers' ``holds`` in the current context."""
        h = self.grippers.GetOutputPort("holds").Eval(self.grippers.GetMyContextFromRoot(self.context))
        return int(round(h[0])), int(round(h[1]))

    def sync_holds(self) -> bool:
        """Re-root the plant and set its constraints to the grippers' holds; True if anything changed."""
        lp, ctx = self.ladder_plant, self.context
        wanted, applied = self.wanted_holds(), lp.holds(ctx)
        if applied == wanted:
            return False
        root = _root_for(lp, ctx, wanted)
        if root != lp.root(ctx):
            lp.set_root(ctx, root)
            if self._on_reroot is not None:
                self._on_reroot(ctx, root)
        lp.set_holds(ctx, wanted)
        return True

    def initialize(self) -> None:
        """Run the diagram's initialization events (initial holds, sequence start), apply the holds, and
        publish the start (logs, drawing): the grippers' initialization event stops ``Initialize`` before
        the initialization publish events, so the publish is forced here."""
        status = self._simulator.Initialize()
        self.sync_holds()
        if status.reason() == status.ReturnReason.kReachedTerminationCondition:
            self.diagram.ForcedPublish(self.context)
        self._initialized = True

    def advance_to(self, t_s: float) -> None:
        """Simulate to time ``t_s`` (s) in one call, switching holds wherever the grippers change them."""
        if not np.isfinite(t_s) or t_s < self.time_s:
            raise ValueError(f"advance_to({t_s!r}): need a finite time >= the current {self.time_s:.6g} s")
        if not self._initialized:
            self.initialize()
        self.sync_holds()  # the context may have been changed between calls
        while True:
            status = self._simulator.AdvanceTo(t_s)
            if status.reason() == status.ReturnReason.kReachedBoundaryTime:
                return
            if HOLDS_CHANGED not in status.FormatMessage():
                raise RuntimeError(
                    f"simulation stopped at t = {status.return_time():.4f} s: {status.FormatMessage()}"
                )
            self.sync_holds()  # (nothing to do if the plant has them already)

    def reset(self) -> None:
        """Back to the diagram's default context (time 0, default state and holds); logs cleared."""
        self.diagram.SetDefaultContext(self.context)
        self.context.SetTime(0.0)
        self._initialized = False


class TraverseSimulator:
    """A traverse of ``ladder`` with ``plans`` (default: planned by ``plan_ladder()``): the diagram, the
    Drake Simulator and the hold switching in one object. Users call :meth:`advance_to`, :meth:`run`,
    :meth:`reset` and :meth:`result`; nothing else is needed.

    The robot starts at rest in swing 0's q0 on bars 1 (left hand) and 0 (right hand); the grippers' and
    the sequencer's initialization events set the initial holds and start the sequence.
    """

    def __init__(
        self,
        params: RobotParams,
        ladder: Ladder,
        plans=None,
        options: TraverseOptions | None = None,
        meshcat=None,
        plan_options: dict | None = None,
    ):
        self.params, self.ladder = params, ladder
        self.options = options or TraverseOptions()
        self.plans = list(plans) if plans is not None else plan_ladder(params, ladder, **(plan_options or {}))
        self.meshcat = meshcat
        self.diagram, self.parts = build_traverse_diagram(params, ladder, self.plans, self.options, meshcat)
        core = self.parts.core
        self._sim = LadderSimulator(
            self.diagram, self.parts.ladder_plant, self.parts.grippers, None if core is None else core.relabel
        )
        self._wall_s = 0.0

    # -- state -------------------------------------------------------------------------------------
    @property
    def context(self):
        return self._sim.context

    @property
    def time_s(self) -> float:
        return self._sim.time_s

    def sequencer_state(self) -> np.ndarray:
        seq = self.parts.sequencer
        return seq.state(seq.GetMyContextFromRoot(self.context))

    @property
    def phase(self) -> Phase:
        return self.parts.sequencer.phase_of(self.sequencer_state())

    @property
    def finished(self) -> bool:
        """All swings caught (DONE) or the traverse failed."""
        return self.phase in (Phase.DONE, Phase.FAILED)

    def time_budget_s(self) -> float:
        """An upper bound on the traverse's duration (s): every swing's prepare, plan and timeout, and each
        retry's timeout and closing."""
        sp = self.parts.sequencer.sp  # the effective ones (max_attempts 1 if the controller can't retry)
        retry_s = (sp.max_attempts - 1) * (sp.retry_timeout_s + sp.close_lead_s + sp.catch_timeout_s)
        return sum(
            sp.reposition_s + sp.hold_s + p.duration_s + sp.catch_timeout_s + retry_s for p in self.plans
        )

    # -- running -----------------------------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Simulate to ``t_s`` (s) in one call (holds switch inside)."""
        start = time.perf_counter()
        self._sim.advance_to(t_s)
        self._wall_s += time.perf_counter() - start

    def run(self, extra_time_s: float = 0.3, check_every_s: float = 0.05) -> TraverseResult:
        """Simulate until the traverse is done or failed, then ``extra_time_s`` more; return the result.

        The phase is checked every ``check_every_s`` of simulated time (the result does not depend on it).
        """
        check_real("TraverseSimulator.run", "extra_time_s", extra_time_s, 0.0, unit="s")
        check_positive("TraverseSimulator.run", "check_every_s", check_every_s, "s")
        budget = self.time_budget_s()
        if self.meshcat is not None:
            self.meshcat.StartRecording()
        while not self.finished and self.time_s < budget - 1e-12:
            self.advance_to(min(self.time_s + check_every_s, budget))
        self.advance_to(self.time_s + extra_time_s)
        if self.meshcat is not None:
            self.meshcat.StopRecording()
            self.meshcat.PublishRecording()
        return self.result()

    def reset(self) -> None:
        """Back to the start: time 0, the initial state and holds, empty logs."""
        self._sim.reset()
        for log in self.parts.logs.values():
            log.FindMutableLog(self.context).Clear()
        self._wall_s = 0.0

    def result(self) -> TraverseResult:
        """The traverse so far: per-swing summaries and the logs."""
        return collect_result(self.params, self.ladder, self.parts, self.context, self._wall_s, self.time_s)


def simulate_traverse(
    params: RobotParams,
    ladder: Ladder,
    plans=None,
    options: TraverseOptions | None = None,
    meshcat=None,
    extra_time_s: float = 0.3,
    plan_options: dict | None = None,
) -> TraverseResult:
    """Plan (unless ``plans`` are given), build and simulate a traverse until it is done or failed, then
    ``extra_time_s`` more (:meth:`TraverseSimulator.run`)."""
    return TraverseSimulator(params, ladder, plans, options, meshcat, plan_options).run(extra_time_s)
