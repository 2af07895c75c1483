"""What every method shares: its options, its raw answer, and a progress bar.

The options check their values when made (``__post_init__``): a value of the wrong type
or outside its range is a :class:`UsageError` naming the option, e.g.
``NlpOptions.starts: expected an integer 1…2147483647, got -2``.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
import numbers
import os
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.point import MusclePoint
from . import MAX_COUNT, MAX_ITERATIONS, MAX_SEED


class UsageError(ValueError):
    """A bad argument of a solve: an unknown method or QP solver (the message lists the
    valid names), an argument of the wrong type or an option outside its range (the
    message, one line, names it)."""


def _shown(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return "an integer beyond 64 bits"
    text = repr(value)
    return text if len(text) <= 60 else f"a {type(value).__name__}"


def check_count(where: str, value: Any, least: int = 1, most: int = MAX_COUNT) -> int:
    """``value`` as an int in least…most; else a :class:`UsageError` naming ``where``."""
    whole = not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Integral)
    if not (whole and least <= int(value) <= most):
        raise UsageError(f"{where}: expected an integer {least}\u2026{most}, got {_shown(value)}")
    return int(value)


def check_real(where: str, value: Any, least: float = 0.0, *, above: bool = False, infinite: bool = False) -> float:
    """``value`` as a float ≥ ``least`` (> with ``above``), finite unless ``infinite``
    allows +∞; else a :class:`UsageError` naming ``where``."""
    sign = ">" if above else "\u2265"
    what = f"a{'' if infinite else ' finite'} number {sign} {least:g}"
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Real)
    try:
        v = float(value) if ok else math.nan
    except OverflowError:  # an int beyond the floats
        v = math.nan
    if math.isnan(v) or (math.isinf(v) and not infinite) or v < least or (above and v == least):
        raise UsageError(f"{where}: expected {what}, got {_shown(value)}")
    return v


def check_flag(where: str, value: Any) -> bool:
    """``value`` as a bool (True or False only)."""
    if not isinstance(value, (bool, np.bool_)):
        raise UsageError(f"{where}: expected True or False, got {_shown(value)}")
    return bool(value)


def check_name(where: str, value: Any, optional: bool = False) -> str | None:
    """``value``, a non-empty string (or None where ``optional``)."""
    if value is None and optional:
        return None
    if not isinstance(value, str) or not value:
        raise UsageError(f"{where}: expected a name (a non-empty string){' or None' if optional else ''}, "
                         f"got {_shown(value)}")
    return value


def check_instance(where: str, value: Any, kind: type, hint: str = "") -> Any:
    """``value`` if it is a ``kind``; else a :class:`UsageError` naming ``where`` and
    what was given (with ``hint``: how to make one)."""
    if not isinstance(value, kind):
        raise UsageError(f"{where}: expected a relaxfinger.{kind.__name__}, got a {type(value).__name__}"
                         + (f" ({hint})" if hint else ""))
    return value


@dataclass
class AlternatingOptions:
    """The alternating method's options (its QPs, sweeps, penalty and polish).

    ``qp_solver``: a CVXPY solver name (CLARABEL, OSQP, …) for the alternating QPs;
    ``qp_solver_options`` go to it; ``canon_backend`` the CVXPY canonicalisation backend
    they are built with. ``max_iterations``: the most alternation sweeps;
    ``min_iterations`` the fewest. ``rho0``, ``rho_growth``, ``rho_max``: the penalty
    continuation (scaled units); ``min_curvature`` the least curvature of the β step.
    ``polish_threshold``: the scaled coupling residual below which the alternation tries
    its active-set polish, for at most ``polish_iterations`` Newton steps (the last
    polish after the sweeps takes up to 100). On a trajectory (at least 16 postures whose
    consecutive angles differ by at most ``trajectory_step`` rad) the alternation first
    runs on one posture in ``trajectory_stride`` (evenly spaced, the first and last
    included) and the others start from the nearest certified one, in up to
    ``seed_rounds`` rounds; postures still open after ``feasibility_check_after`` sweeps
    are polished from the LP relaxation's point.

    The common options (:class:`Options`: ``trace``, ``progress``, ``warm_start``) are
    read here under the same names; :meth:`Options.for_method` sets them."""

    qp_solver: str = "CLARABEL"
    qp_solver_options: dict[str, Any] = field(default_factory=dict)
    canon_backend: str | None = "COO"
    max_iterations: int = 200
    min_iterations: int = 1
    rho0: float = 2000.0
    rho_growth: float = 5.0
    rho_max: float = 1e6
    min_curvature: float = 1e-2
    polish_threshold: float = float("inf")
    polish_iterations: int = 8
    trajectory_stride: int = 40
    feasibility_check_after: int = 8
    seed_rounds: int = 6
    trajectory_step: float = 0.1
    trace: bool = field(default=False, init=False)
    progress: bool = field(default=False, init=False)
    warm_start: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        w = "AlternatingOptions."
        self.qp_solver = str(check_name(w + "qp_solver", self.qp_solver))
        given = self.qp_solver_options
        if not (isinstance(given, Mapping) and all(isinstance(k, str) for k in given)):
            raise UsageError(f"{w}qp_solver_options: expected a dict of the QP solver's options by name, "
                             f"got {_shown(self.qp_solver_options)}")
        self.qp_solver_options = dict(self.qp_solver_options)
        self.canon_backend = check_name(w + "canon_backend", self.canon_backend, optional=True)
        self.max_iterations = check_count(w + "max_iterations", self.max_iterations, 1, MAX_ITERATIONS)
        self.min_iterations = check_count(w + "min_iterations", self.min_iterations, 0)
        self.rho0 = check_real(w + "rho0", self.rho0, above=True)
        self.rho_growth = check_real(w + "rho_growth", self.rho_growth, 1.0)
        self.rho_max = check_real(w + "rho_max", self.rho_max, self.rho0)
        self.min_curvature = check_real(w + "min_curvature", self.min_curvature, above=True)
        self.polish_threshold = check_real(w + "polish_threshold", self.polish_threshold, infinite=True)
        self.polish_iterations = check_count(w + "polish_iterations", self.polish_iterations, 0)
        self.trajectory_stride = check_count(w + "trajectory_stride", self.trajectory_stride)
        self.feasibility_check_after = check_count(w + "feasibility_check_after", self.feasibility_check_after)
        self.seed_rounds = check_count(w + "seed_rounds", self.seed_rounds, 0)
        self.trajectory_step = check_real(w + "trajectory_step", self.trajectory_step, infinite=True)


@dataclass
class NlpOptions:
    """The direct NLP's options (the slsqp and ipopt methods).

    ``max_iterations``: the most SLSQP or IPOPT iterations of one local solve (each
    method raises it to its own floor, 200 iterations); ``tolerance`` SLSQP's ``ftol``
    and IPOPT's ``tol`` (raised to their floors). ``starts``/``seed``: seeded multistart
    (one start: each posture starts from the previous one's solution).

    The common options (:class:`Options`) are read here under the same names;
    :meth:`Options.for_method` sets them."""

    max_iterations: int = 200
    tolerance: float = 1e-12
    starts: int = 1
    seed: int = 0
    trace: bool = field(default=False, init=False)
    progress: bool = field(default=False, init=False)
    warm_start: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        self.max_iterations = check_count("NlpOptions.max_iterations", self.max_iterations, 1, MAX_ITERATIONS)
        self.tolerance = check_real("NlpOptions.tolerance", self.tolerance, above=True)
        self.starts = check_count("NlpOptions.starts", self.starts)
        self.seed = check_count("NlpOptions.seed", self.seed, 0, MAX_SEED)


def iteration_limit_fault(value) -> str | None:
    """What is wrong with ``value`` as a ``max_iterations`` (None if nothing): it must
    be an integer from 1 to :data:`MAX_ITERATIONS`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        return f"expected an integer 1\u2026{MAX_ITERATIONS}, got {value!r}"
    if not 1 <= value <= MAX_ITERATIONS:
        return f"expected an integer 1\u2026{MAX_ITERATIONS}, got {value}"
    return None


#: The options of the common group, copied into a method's own (:meth:`Options.for_method`).
COMMON_OPTIONS = ("trace", "progress", "warm_start")


@dataclass
class Options:
    """Options of a solve: the common ones, and each method family's own.

    ``trace``: keep the alternation's per-sweep merit, cost, residual and β.
    ``progress``: draw progress on stderr. ``warm_start``: the direct NLP methods start
    each posture from the previous one's solution (off: from the neutral start), and on
    a trajectory the alternation seeds postures from their certified neighbours.
    ``alternating``: the alternating method's options; ``nlp``: the direct NLP's
    (slsqp, ipopt). A method receives its own group with the common options set
    (:meth:`for_method`)."""

    trace: bool = False
    progress: bool = False
    warm_start: bool = True
    alternating: AlternatingOptions = field(default_factory=AlternatingOptions)
    nlp: NlpOptions = field(default_factory=NlpOptions)

    def __post_init__(self) -> None:
        for name in COMMON_OPTIONS:
            setattr(self, name, check_flag(f"Options.{name}", getattr(self, name)))
        check_instance("Options.alternating", self.alternating, AlternatingOptions,
                       "e.g. relaxfinger.AlternatingOptions(qp_solver='OSQP')")
        check_instance("Options.nlp", self.nlp, NlpOptions, "e.g. relaxfinger.NlpOptions(starts=5, seed=1)")

    @property
    def qp_solver(self) -> str:
        """The alternation's QP solver (the result's ``qp_solver``)."""
        return self.alternating.qp_solver

    def for_method(self, group: str | None) -> AlternatingOptions | NlpOptions | Options:
        """The options a method whose own group is ``group`` ("alternating", "nlp", or
        None for a method with no options of its own) reads, under the names it reads
        them: a copy of its group with the common options set (None: these options)."""
        if group is None:
            return self
        own = dataclasses.replace(self.alternating if group == "alternating" else self.nlp)
        for name in COMMON_OPTIONS:
            setattr(own, name, getattr(self, name))
        return own

    def to_json(self, group: str | None = "alternating") -> dict[str, Any]:
        """The options as one flat table, by their names in the result JSON's
        ``options``; ``max_iterations`` is that of the method's ``group`` (the problem
        file and the command line set the alternation's sweeps and the direct NLP's
        iterations alike)."""
        a, nlp = self.alternating, self.nlp
        most = nlp.max_iterations if group == "nlp" else a.max_iterations
        return {"qp_solver": a.qp_solver, "qp_solver_options": dict(a.qp_solver_options),
                "canon_backend": a.canon_backend, "max_iterations": most, "min_iterations": a.min_iterations,
                "tolerance": nlp.tolerance, "starts": nlp.starts, "seed": nlp.seed, "rho0": a.rho0,
                "rho_growth": a.rho_growth, "rho_max": a.rho_max, "min_curvature": a.min_curvature,
                "polish_threshold": a.polish_threshold, "polish_iterations": a.polish_iterations,
                "trace": self.trace, "warm_start": self.warm_start, "trajectory_stride": a.trajectory_stride,
                "feasibility_check_after": a.feasibility_check_after, "seed_rounds": a.seed_rounds,
                "trajectory_step": a.trajectory_step}


@dataclass
class RawSolution:
    """A method's answer for all postures, before relaxfinger's own checks.

    Arrays have one row per posture: ``point`` the muscle point (force (n, 6) N,
    activation and strain (n, 6), β (n, 4); read also as ``force``, ``activation``,
    ``strain``, ``beta``). ``iterations`` (n,), ``messages`` one string per posture
    (empty when the method has nothing to say), ``time_s`` the in-process solve time
    (total), ``kkt_point`` (n,) where the method proved the point a KKT point of the
    lifted problem, ``trace`` optional per-posture iteration records; ``lam`` (n, 3) the
    equilibrium multipliers (per unit cost, the sign convention of
    :mod:`relaxfinger.certificate.bounds`) of the postures proved KKT points, NaN
    elsewhere: the certificate's dual bound starts from them instead of polishing again.
    ``timings`` the seconds the method spent by stage ("build", "qp", "polish", "lp",
    "total", …; empty where it does not say)."""

    point: MusclePoint
    iterations: np.ndarray
    messages: list[str]
    time_s: float
    kkt_point: np.ndarray | None = None
    trace: list | None = None
    posture_time_s: np.ndarray | None = None
    lam: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def force(self) -> np.ndarray:
        """(n, 6) N, the point's forces."""
        return self.point.force

    @property
    def activation(self) -> np.ndarray:
        """(n, 6), the point's activations."""
        return self.point.activation

    @property
    def strain(self) -> np.ndarray:
        """(n, 6), the point's strains."""
        return self.point.strain

    @property
    def beta(self) -> np.ndarray:
        """(n, 4), the point's β."""
        return self.point.beta

    @classmethod
    def without_point(cls, n: int, message: str) -> RawSolution:
        """The answer of ``n`` postures at which a method returned nothing: no point (NaN),
        ``message`` at each (the checks then fail them, and the feasibility LPs say
        whether their load could have been balanced at all)."""
        return cls(point=MusclePoint.nan(n), iterations=np.zeros(n, dtype=np.int64), messages=[message] * n,
                   time_s=0.0, kkt_point=np.zeros(n, dtype=bool), lam=np.full((n, 3), np.nan))


@dataclass
class MultistartSolution(RawSolution):
    """A :class:`RawSolution` of a direct-NLP method (slsqp, ipopt) with the record of
    every local run: ``multistart[p]`` lists the runs of posture p as in
    :attr:`relaxfinger.formulation.direct_nlp.DirectSolution.multistart`."""

    multistart: list = field(default_factory=list)


def join_solutions(parts: list[RawSolution]) -> RawSolution:
    """One answer from the answers of consecutive groups of postures, in order: rows
    joined, times and timings summed; a per-posture record (``trace``, ``multistart``,
    ``posture_time_s``) that some parts lack is empty (or NaN) for their postures."""
    if len(parts) == 1:
        return parts[0]
    sizes = [len(p.point) for p in parts]

    def rows(name: str, empty):
        values = [getattr(p, name, None) for p in parts]
        if all(v is None for v in values):
            return None
        return [x for v, m in zip(values, sizes, strict=True)
                for x in (v if v is not None else [empty() for _ in range(m)])]

    def stacked(name: str, fill) -> np.ndarray | None:
        values = [getattr(p, name) for p in parts]
        known = [np.asarray(v) for v in values if v is not None]
        if not known:
            return None
        return np.concatenate([np.asarray(v) if v is not None else np.full((m,) + known[0].shape[1:], fill)
                               for v, m in zip(values, sizes, strict=True)])

    timings: dict[str, float] = {}
    for p in parts:
        for key, value in p.timings.items():
            timings[key] = timings.get(key, 0.0) + value
    kind = next((type(p) for p in parts if hasattr(p, "multistart")), RawSolution)
    fields_ = dict(
        point=MusclePoint.join([p.point for p in parts]),
        iterations=np.concatenate([np.asarray(p.iterations, dtype=np.int64) for p in parts]),
        messages=[m for p in parts for m in (p.messages or [""] * len(p.point))],
        time_s=sum(p.time_s for p in parts), kkt_point=stacked("kkt_point", False), trace=rows("trace", list),
        posture_time_s=stacked("posture_time_s", np.nan), lam=stacked("lam", np.nan), timings=timings)
    if kind is not RawSolution:
        fields_["multistart"] = rows("multistart", list)
    return kind(**fields_)


class progress:
    """Progress on stderr, for a person watching: drawn as a bar where stderr is a
    terminal (or RELAXFINGER_PROGRESS=1), else a plain line every few seconds once a run
    has taken that long (a short run stays silent); nothing unless ``enabled``.

    A method's bar: ``update(i, done, n)`` redraws it (step ``i``, or no step when None;
    ``done`` of ``n`` ``unit``); the steps shown are counted over the whole run, so they
    never go back when a method starts a new round of sweeps. Inside a run's pipeline
    (:meth:`pipeline`) a method's bar draws nothing itself: its counts go to the run's
    bar, which counts the postures solved, certified and written over the whole run."""

    #: Seconds between the plain lines where stderr is not a terminal (the first one too).
    LINE_EVERY_S = 5.0
    _pipeline: contextvars.ContextVar = contextvars.ContextVar("relaxfinger_pipeline", default=None)

    def __init__(self, total: int, label: str, enabled: bool, unit: str = "postures"):
        self.total = max(int(total), 1)
        self.label = label
        self.unit = unit
        self.terminal = os.environ.get("RELAXFINGER_PROGRESS", "") == "1" or sys.stderr.isatty()
        self.outer = self._pipeline.get()
        self.enabled = enabled and self.outer is None
        self.t0 = time.perf_counter()
        self._last = 0.0
        self._lines = 0
        self._step = self._step_base = self._last_i = 0

    def _steps(self, i) -> int | None:
        """Step ``i`` of the method as a count over the run: a method that starts its
        sweeps again from 0 continues the count."""
        if i is None:
            return None
        if i < self._last_i:
            self._step_base += self._last_i
        self._last_i = i
        self._step = max(self._step, self._step_base + i)
        return self._step

    def update(self, i: int | None, done: int, n: int, final: bool = False) -> None:
        """Step ``i`` (or None), ``done`` of ``n`` done; ``final`` draws it whatever the clock."""
        step = self._steps(i)
        if self.outer is not None:
            self.outer.method_update(step, done, n, final)
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.terminal:
            if now - self._last < 0.1 and done < n and not final:
                return
            self._last = now
            step_text = "" if step is None else f"  step {step}"
            self._draw(f"{self.label} [{_bar(done / max(n, 1))}] {done}/{n} {self.unit}{step_text}  "
                       f"{now - self.t0:6.2f} s")
        elif now - self.t0 >= self.LINE_EVERY_S and now - self._last >= self.LINE_EVERY_S:
            self._last = now
            self._line(f"{self.label}: {done}/{n} {self.unit}" + ("" if step is None else f", step {step}")
                       + f" ({now - self.t0:.1f} s)")

    def _draw(self, text: str) -> None:
        sys.stderr.write("\r" + text)
        sys.stderr.flush()
        self._lines = max(self._lines, 1)

    def _line(self, text: str) -> None:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()
        self._lines += 1

    def close(self) -> None:
        """End the bar's line (where one was drawn)."""
        if self.enabled and self.terminal and self._lines:
            sys.stderr.write("\n")
            sys.stderr.flush()

    @classmethod
    def passed(cls, stage: str, k: int) -> None:
        """``k`` more postures of the chunk being solved here went through ``stage``
        (e.g. a block of the certificate): counted on the run's bar, if one is drawn."""
        bar = cls._pipeline.get()
        if bar is not None:
            bar.chunk_passed(stage, k)

    @classmethod
    @contextlib.contextmanager
    def pipeline(cls, total: int, label: str, enabled: bool, stages=("solved", "certified", "written")):
        """The bar of a whole run of ``total`` postures through ``stages``, for the
        duration of the ``with`` block; methods' bars inside it report to it."""
        bar = _PipelineBar(total, label, enabled, tuple(stages))
        token = cls._pipeline.set(bar if bar.enabled else None)
        try:
            yield bar
        finally:
            cls._pipeline.reset(token)
            bar.close()


def _bar(frac: float, width: int = 30) -> str:
    filled = int(width * min(max(frac, 0.0), 1.0))
    return "#" * filled + "-" * (width - filled)


class _PipelineBar(progress):
    """A run's bar (:meth:`progress.pipeline`): each posture counts once per stage, so
    the bar reaches its end when every posture is solved, certified and written; a
    clock redraws it (or prints the plain line) while a long step reports nothing."""

    def __init__(self, total: int, label: str, enabled: bool, stages: tuple[str, ...]):
        super().__init__(total, label, enabled)
        self.outer = None
        self.stages = stages
        self.count = dict.fromkeys(stages, 0)
        self.current = ""
        self._base = dict(self.count)            # per stage, before the chunk being solved here
        self._in_chunk = dict.fromkeys(stages, 0)  # of that chunk, so far
        self._steps_before = 0  # the methods' steps in the chunks before this one
        self._chunk_step = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._clock = None
        if self.enabled:
            self._clock = threading.Thread(target=self._tick, daemon=True, name="relaxfinger-progress")
            self._clock.start()

    # what the pipeline reports
    @contextlib.contextmanager
    def solving(self, start: int):
        """A chunk from posture ``start`` is being solved here; its method reports to the bar."""
        with self._lock:
            self._base, self._in_chunk, self.current = dict(self.count), dict.fromkeys(self.stages, 0), "solving"
        try:
            yield self
        finally:
            with self._lock:
                self._steps_before += self._chunk_step or 0
                self._chunk_step = None

    def method_update(self, step, done: int, n: int, final: bool = False) -> None:
        with self._lock:
            # Once the method has finished, every posture of the chunk has been through
            # the solve (with an answer or not), and the certificate runs.
            finished = final or done >= n
            self._in_chunk["solved"] = max(self._in_chunk["solved"], n if finished else done)
            if step is not None:
                self._chunk_step = max(self._chunk_step or 0, step)
            if finished:
                self.current = "certifying" if "certified" in self.stages else "checking"
        self._render(force=finished)

    def chunk_passed(self, stage: str, k: int) -> None:
        with self._lock:
            if stage in self._in_chunk:
                self._in_chunk[stage] += int(k)
        self._render(force=True)

    def doing(self, what: str) -> None:
        with self._lock:
            self.current = what
        self._render(force=True)

    def advance(self, **counts: int) -> None:
        with self._lock:
            for stage, k in counts.items():
                if stage in self.count:
                    self.count[stage] = min(self.total, self.count[stage] + int(k))
            self.current = ""  # until the pipeline says what comes next
        self._render(force=True)

    # drawing
    def _shown(self) -> tuple[dict[str, int], float]:
        shown = {s: min(self.total, max(self.count[s], self._base[s] + self._in_chunk[s])) for s in self.stages}
        return shown, sum(shown.values()) / (self.total * len(self.stages))

    def _text(self, now: float, terminal: bool) -> str:
        shown, frac = self._shown()
        counts = ", ".join(f"{s} {shown[s]}/{self.total}" for s in self.stages)
        steps = self._steps_before + (self._chunk_step or 0)
        step = f", step {steps}" if steps else ""
        doing = f" ({self.current})" if self.current and frac < 1 else ""
        if terminal:
            return f"{self.label} [{_bar(frac)}] {counts}{step}{doing}  {now - self.t0:6.1f} s"
        return f"{self.label}: {counts}{step}{doing} ({now - self.t0:.1f} s)"

    def _render(self, force: bool = False) -> None:
        if not self.enabled:
            return
        with self._lock:
            now = time.perf_counter()
            if self.terminal:
                if force or now - self._last >= 0.1:
                    self._last = now
                    self._draw(self._text(now, True))
            elif now - self.t0 >= self.LINE_EVERY_S and now - self._last >= self.LINE_EVERY_S:
                self._last = now
                self._line(self._text(now, False))

    def _tick(self) -> None:
        while not self._stop.wait(0.5):
            self._render()

    def close(self) -> None:
        if self._clock is not None:
            self._stop.set()
            self._clock.join()
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.terminal:
            if self._lines:
                self._draw(self._text(now, True))
                sys.stderr.write("\n")
                sys.stderr.flush()
        elif self._lines:  # a run long enough to have said something says that it ended
            self._line(self._text(now, False))
