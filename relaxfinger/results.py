"""One honest result type for every method: what was found, whether relaxfinger's own
checks passed, and why not where they did not (docs/contract.md, result JSON).

A posture's fields are declared once, in :data:`FIELDS` (name, elements, unit, label,
how each is kept, which outputs carry it); the columns, the posture, the text of the
result JSON and the tidy CSV, and the exports' lists are made from that table.

The answers are kept by column (:class:`PostureColumns`, one array row per posture, one
object per chunk of postures); :attr:`SolveResult.postures` builds a
:class:`PostureResult` only for the posture asked for, so a long trial costs the memory
of its numbers only."""

from __future__ import annotations

import bisect
import csv
import dataclasses
import enum
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import __version__
from .model.params import BETA_MUSCLES, JOINTS, MOMENT_ARMS, MUSCLES


class Status(enum.StrEnum):
    """A posture's status, from relaxfinger's own checks (docs/contract.md): ``optimal``
    (the answer passes the checks), ``infeasible`` (the feasibility LPs prove that the
    muscles cannot balance the load), ``failed`` (the answer fails the checks, and the
    load may be balanced). The value is the word the result JSON writes."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


#: The statuses in the order of :attr:`PostureColumns.status`'s indices.
STATUSES: tuple[Status, ...] = tuple(Status)


@dataclass(frozen=True)
class Diagnosis:
    """Why a posture has no answer. ``kind`` is ``infeasible`` (the muscles cannot balance
    the load: ``joints`` the per-joint required moment and range, ``shortfall_Nm`` the
    feasibility LP's gap; formulation.feasibility) or ``failed`` (``checks_failed`` the
    checks the returned point fails)."""

    kind: str
    message: str
    joints: list[dict[str, Any]] | None = None
    shortfall_Nm: float | None = None
    checks_failed: list[str] | None = None
    #: What the method returned at the posture, which is not an answer (the posture's own
    #: numbers are null): :func:`last_iterate_record`, None where there was nothing.
    last_iterate: dict[str, Any] | None = None

    @classmethod
    def from_json(cls, record: dict[str, Any]) -> Diagnosis:
        """The diagnosis of a JSON record (:meth:`to_json`, or the feasibility LPs' record)."""
        return cls(kind=record["kind"], message=record["message"], joints=record.get("joints"),
                   shortfall_Nm=record.get("shortfall_Nm"), checks_failed=record.get("checks_failed"),
                   last_iterate=record.get("last_iterate"))

    def to_json(self) -> dict[str, Any]:
        """The posture's ``diagnosis`` record of the result JSON (docs/contract.md)."""
        out: dict[str, Any] = {"kind": self.kind, "message": self.message}
        if self.kind == Status.INFEASIBLE:
            out.update(joints=self.joints, shortfall_Nm=self.shortfall_Nm)
        else:
            out["checks_failed"] = self.checks_failed
        if self.last_iterate is not None:
            out["last_iterate"] = self.last_iterate
        return out


@dataclass(frozen=True)
class Certificate:
    """How a posture's lower bound was reached (relaxfinger.certificate.certify): the gap
    ``tolerance``, the stage that closed the gap (``closed_by``), the branch-and-bound
    ``nodes``, the ``reason`` a larger gap remains ("" when none), and ``method_cost``,
    the method's own cost where the certificate found a cheaper point that replaced its
    answer (None where the answer is the method's)."""

    tolerance: float | None
    closed_by: str | None
    nodes: int
    reason: str = ""
    method_cost: float | None = None

    @property
    def improved(self) -> bool:
        """Whether the answer is the certificate's cheaper point, not the method's."""
        return self.method_cost is not None

    def to_json(self) -> dict[str, Any]:
        """The posture's ``certificate`` record of the result JSON (docs/contract.md)."""
        out: dict[str, Any] = {"tolerance": self.tolerance, "closed_by": self.closed_by, "nodes": self.nodes}
        if self.reason:
            out["reason"] = self.reason
        if self.method_cost is not None:
            out["method_cost"] = self.method_cost
            out["improved"] = True
        return out


def length_change_m(strain, params) -> np.ndarray:
    """Δl = ε · l0/ia (m): ε is a strain of the muscle belly, whose optimal length is the
    fibre length l0 over the index of architecture ia (Maurel's force-length law narrows
    with ia in ε, as a belly strain does; docs/model.md §5)."""
    return np.asarray(strain, dtype=float) * params.muscle_length


#: The reproducibility contract (docs/contract.md, "Reproducibility"): on another machine,
#: BLAS or thread count, a number of an answer (forces, activations, strains, length
#: changes, costs, lower bounds) may differ from the committed one by at most
#: ``REPRODUCE_RTOL`` of its size plus ``REPRODUCE_ATOL`` in its own unit (N, N·m, or none),
#: and a gap by ``REPRODUCE_ATOL``. Sums and products round differently with other SIMD
#: kernels and BLAS blockings (about 1e-16 relative each); on the committed problems,
#: solved by every method under a second numpy dispatch and OpenBLAS kernel, the answers
#: moved by at most 7e-14 relative in a cost, 2e-15 in a bound, 2e-13 N in a force and
#: 2e-12 in a pinned β (``python tools/answers.py --within``): the tolerances leave a
#: factor of 50 or more.
REPRODUCE_RTOL = 1e-10
REPRODUCE_ATOL = 1e-10
#: A β interval's ends are found by a search that stops within about 1e-10, and an end
#: moved by 7e-11 between the two numerics: they reproduce within ``INTERVAL_ATOL``. A β
#: is reproduced when it lies in its committed interval (so widened): where the interval
#: is wide, every β in it is an equally good answer, and which one a method returns
#: follows the rounding (a free β moved by 2e-5 between the two numerics).
INTERVAL_ATOL = 1e-8
#: The numbers of a posture that the contract covers, compared by :func:`reproduces`.
REPRODUCED = ("force_N", "activation", "neural_activation", "strain", "length_change_m")


def reproduces(committed, recomputed, rtol: float = REPRODUCE_RTOL, atol: float = REPRODUCE_ATOL) -> bool:
    """Whether two numbers (or arrays of one shape) agree within the reproducibility
    contract: |a − b| ≤ atol + rtol · max(|a|, |b|) element by element, NaN only where both
    are NaN."""
    a = np.asarray(committed, dtype=float)
    b = np.asarray(recomputed, dtype=float)
    both_nan = np.isnan(a) & np.isnan(b)
    with np.errstate(invalid="ignore"):
        close = (a == b) | (np.abs(a - b) <= atol + rtol * np.maximum(np.abs(a), np.abs(b)))
    return bool(np.all(close | both_nan))


def posture_differences(committed: dict, recomputed: dict) -> list[str]:
    """What of a recomputed posture of the result JSON the reproducibility contract does
    not allow, against the committed one: another status; a force, activation, strain or
    length change, the cost or the lower bound outside :func:`reproduces`; a gap more than
    ``REPRODUCE_ATOL`` away; a β interval's end more than ``INTERVAL_ATOL`` away, or a β
    outside its committed interval so widened. Empty when the posture reproduces.
    Residuals, iterations and times are not covered."""
    a, b = committed, recomputed
    if a["status"] != b["status"]:
        return [f"status {a['status']} vs {b['status']}"]
    found = [f"{key} {a[key]!r} vs {b[key]!r}" for key in ("cost", "lower_bound")
             if not reproduces(_json_number(a.get(key)), _json_number(b.get(key)))]
    if not reproduces(_json_number(a.get("gap")), _json_number(b.get("gap")), rtol=0.0):
        found.append(f"gap {a.get('gap')!r} vs {b.get('gap')!r}")
    for key in REPRODUCED:
        found += [f"{key}.{m} {v!r} vs {b[key].get(m)!r}" for m, v in (a.get(key) or {}).items()
                  if not reproduces(_json_number(v), _json_number(b[key].get(m)))]
    spans, others = a.get("beta_interval") or {}, b.get("beta_interval") or {}
    for m, beta in (a.get("beta") or {}).items():
        span, other, mine = _json_numbers(spans.get(m)), _json_numbers(others.get(m)), _json_number(b["beta"].get(m))
        if not reproduces(span, other, 0.0, INTERVAL_ATOL):
            found.append(f"beta_interval.{m} {spans.get(m)!r} vs {others.get(m)!r}")
        if beta is None or np.isnan(mine):  # a muscle without force: β is not an answer
            inside = beta is None and np.isnan(mine)
        elif np.all(np.isfinite(span)):
            inside = span[0] - INTERVAL_ATOL <= mine <= span[1] + INTERVAL_ATOL
        else:  # no interval: β itself is compared
            inside = reproduces(_json_number(beta), mine)
        if not inside:
            found.append(f"beta.{m} {mine!r} against {beta!r} in {spans.get(m)!r}")
    return found


def _json_numbers(span) -> np.ndarray:
    """A β interval of the JSON as two numbers, NaN where absent."""
    return np.array([np.nan, np.nan]) if span is None else np.array([_json_number(v) for v in span])


def _json_number(value) -> float:
    """A JSON number, with null as NaN."""
    return np.nan if value is None else float(value)


#: The packages an answer and its report depend on, whose versions a result's
#: ``environment`` and a report's manifest record (the same list in both).
PACKAGES = ("relaxfinger", "numpy", "scipy", "cvxpy", "clarabel", "osqp", "highspy", "matplotlib", "casadi")


def package_versions() -> dict[str, str]:
    """The installed version of each of :data:`PACKAGES` (those not installed left out):
    the one list a result's ``environment`` and a report's manifest record."""
    from importlib import metadata  # 60 ms to import: not at start-up

    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return versions


def environment() -> dict:
    """Versions of Python and of the numerical packages the answer depends on, the
    machine, and what its last digits depend on (:func:`numerics`): a result's
    ``environment``."""
    import platform

    return {"python": platform.python_version(), **package_versions(), "machine": platform.machine(),
            "numerics": numerics()}


#: The environment variables that choose numpy's SIMD kernels and the BLAS's kernel and threads.
NUMERIC_VARIABLES = ("NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
                     "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def numerics() -> dict:
    """What the last digits of an answer depend on besides the versions (the
    reproducibility contract, docs/contract.md): the CPU features numpy's kernels
    dispatch on (``baseline``, and the optional ones ``found`` and ``not_found`` on this
    CPU), every BLAS loaded in the process with its version, kernel (``architecture``) and
    thread count (as threadpoolctl reports them), and the variables that choose them."""
    import os

    from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
    from threadpoolctl import threadpool_info

    blas = [{"library": d.get("internal_api"), "version": d.get("version"), "architecture": d.get("architecture"),
             "threads": d.get("num_threads"), "file": os.path.basename(d.get("filepath") or "")}
            for d in threadpool_info() if d.get("user_api") == "blas"]
    return {"cpu_baseline": list(__cpu_baseline__),
            "cpu_found": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
            "cpu_not_found": [f for f in __cpu_dispatch__ if not __cpu_features__.get(f)],
            "blas": blas, "cpu_count": os.cpu_count(),
            "variables": {v: os.environ[v] for v in NUMERIC_VARIABLES if v in os.environ}}


@dataclass(frozen=True)
class PostureResiduals:
    """What relaxfinger's own checks measured at one posture's answer: ``equilibrium_Nm``
    the largest |joint moment of the muscles + M_ext| (N·m), ``hill_N`` the largest
    |F − Fmax (a f(ε) + fp(ε))| (N), ``bounds`` the largest violation of the bounds
    (dimensionless); NaN where there is no answer."""

    equilibrium_Nm: float
    hill_N: float
    bounds: float

    def items(self) -> list[tuple[str, float]]:
        """(name, value) in the order of :data:`RESIDUALS` (the JSON's and the CSV's)."""
        return [(name, getattr(self, name)) for name in RESIDUALS]

    def to_json(self) -> dict[str, float | None]:
        """The JSON's ``residuals`` (null where not finite)."""
        return {k: (None if not np.isfinite(v) else float(v)) for k, v in self.items()}


# ----------------------------------------------------------------- the fields of a posture

#: How a field is kept and written (:attr:`Field.kind`). A number is NaN where it is not
#: finite, which the JSON writes as null and the CSVs as an empty value.
NUMBER = "number"  # floats, one row (or one per element) per posture
OPTIONAL = "optional"  # floats, NaN where the posture has none (None in PostureResult), or no column at all
COUNT = "count"  # integers
FLAG = "flag"  # booleans
STATUS = "status"  # indices into STATUSES, written as the status's word
INTERVAL = "interval"  # (4, 2) [min, max] per β, the whole record null where the posture has none
OWN = "own"  # kept and written by code of its own: the index, the certificate and diagnosis records, the message


@dataclass(frozen=True)
class Field:
    """One entry of a posture's record, declared once in :data:`FIELDS`. ``name`` is its
    attribute in :class:`PostureColumns` and :class:`PostureResult` and its JSON key
    (``key`` where the JSON's differs); ``of`` the names of its elements (a number per
    joint, moment arm, muscle or β; empty for one number); ``unit`` its SI unit (""
    none), which a name ends in (``_N``, ``_Nm`` for N·m, ``_m``, ``_rad``, ``_s``);
    ``label`` what it is; ``kind`` how it is kept. Every field is in the JSON; ``csv``
    puts it in the tidy CSV, ``wide`` (a file stem) and ``sto`` (a Storage file's kind)
    in the exports of io.exports (a column per element). ``answer``: part of the answer, NaN at a posture
    without one; ``residual``: one of relaxfinger's checks (in the JSON's ``residuals``,
    a ``residual_<name>`` row of the CSV); ``derive``: computed from the other fields
    (given their columns, or one posture's values, by name) when they are made."""

    name: str
    of: tuple[str, ...] = ()
    unit: str = ""
    label: str = ""
    kind: str = NUMBER
    key: str = ""
    csv: bool = False
    wide: str = ""
    sto: str = ""
    answer: bool = False
    residual: bool = False
    derive: Callable[[Mapping[str, Any]], Any] | None = None

    @property
    def json_key(self) -> str:
        """Its key in a posture's record of the result JSON."""
        return self.key or self.name

    @property
    def csv_name(self) -> str:
        """Its ``quantity`` in the tidy CSV."""
        return f"residual_{self.name}" if self.residual else self.name

    @property
    def given(self) -> bool:
        """Whether :class:`PostureColumns` is given it: an array with a row per posture."""
        return self.kind != OWN and self.derive is None


def _gap(values: Mapping[str, Any]) -> Any:
    """(cost − lower bound) / cost, NaN without a bound or a positive finite cost."""
    cost, lower = np.asarray(values["cost"], dtype=float), np.asarray(values["lower_bound"], dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = (cost - lower) / cost
    return np.where(np.isfinite(lower) & np.isfinite(cost) & (cost > 0), g, np.nan)


#: Every entry of a posture's record, in the order of the result JSON (docs/contract.md):
#: the one declaration the columns, the posture, the JSON and CSV writers and the exports
#: are made from. A new quantity is a new row (with ``derive``, or its keyword in
#: relaxfinger.pipeline.assemble_chunk); a key of the JSON is never renamed.
FIELDS: tuple[Field, ...] = (
    Field("index", kind=OWN, label="the posture's index in the problem, from 0"),
    Field("status", kind=STATUS, csv=True, label="optimal, infeasible or failed, by relaxfinger's checks"),
    Field("angles_rad", JOINTS, "rad", "joint angles θ"),
    Field("mext_Nm", JOINTS, "N·m", "the total external moment M_ext, flexing positive"),
    Field("moment_arms_m", MOMENT_ARMS, "m", "moment arms at the posture"),
    Field("beta", BETA_MUSCLES, "", "distribution coefficients β; NaN where the muscle has no force (unidentified)",
          csv=True, wide="beta", answer=True),
    Field("beta_interval", BETA_MUSCLES, "", "[min, max] of each β over all optimal solutions", kind=INTERVAL),
    Field("force_N", MUSCLES, "N", "muscle forces F", csv=True, wide="forces_N", sto="force", answer=True),
    Field("activation", MUSCLES, "", "activations a", csv=True, wide="activations", sto="activation", answer=True),
    Field("strain", MUSCLES, "", "strains ε of the muscle bellies", csv=True, wide="strains", answer=True),
    Field("length_change_m", MUSCLES, "m", "length changes Δl = ε · l0/ia", csv=True, wide="length_changes_m",
          answer=True),
    Field("neural_activation", MUSCLES, "", "neural activations u", csv=True, wide="neural_activations", answer=True),
    Field("cost", (), "", "the paper's cost Σ (F/Fmax)² + a² + (ε/ε_max)²", csv=True, answer=True),
    Field("lower_bound", (), "", "a proven lower bound on the posture's global optimum", kind=OPTIONAL),
    Field("gap", (), "", "(cost − lower bound)/cost, the proven relative distance to the optimum", kind=OPTIONAL,
          derive=_gap),
    Field("kkt_point", key="certified_kkt", kind=FLAG,
          label="whether the method proved the answer a KKT point of the lifted problem"),
    Field("certificate", kind=OWN, label="how the lower bound was reached"),
    Field("equilibrium_Nm", (), "N·m", "the largest |joint moment of the muscles + M_ext|", csv=True, residual=True),
    Field("hill_N", (), "N", "the largest |F − Fmax (a f(ε) + fp(ε))|", csv=True, residual=True),
    Field("bounds", (), "", "the largest violation of the bounds", csv=True, residual=True),
    Field("iterations", kind=COUNT, label="the method's iterations at the posture"),
    Field("time_s", (), "s", "the method's time at the posture, where it times postures", kind=OPTIONAL),
    Field("diagnosis", kind=OWN, label="why the posture has no answer"),
    Field("message", kind=OWN, label="a one-line explanation"),
)


def _output_rank(f: Field) -> tuple[int, bool, bool]:
    # The tidy CSV, the wide CSVs and last_iterate list the muscles' numbers, then β's,
    # then the posture's own (its residuals and its status last).
    return (0 if f.of == MUSCLES else 1 if f.of == BETA_MUSCLES else 2), f.kind == STATUS, f.residual


#: The fields in the order of the tidy CSV's rows and of the exports.
OUTPUT_ORDER: tuple[Field, ...] = tuple(sorted(FIELDS, key=_output_rank))
#: The fields of the tidy CSV, in its row order.
CSV_FIELDS = tuple(f for f in OUTPUT_ORDER if f.csv)
#: The per-muscle quantities of the tidy CSV, in its row order.
CSV_QUANTITIES = tuple(f.name for f in CSV_FIELDS if f.of == MUSCLES)
#: The numbers of a posture that are its answer: NaN (null in the JSON, empty in the
#: CSVs, NaN in the .sto files) at a posture without an answer, whatever the method
#: returned there (kept, for the diagnosis, as ``last_iterate``).
ANSWER = tuple(f.name for f in OUTPUT_ORDER if f.answer)
#: The residuals of relaxfinger's checks, in the order of a posture's ``residuals``.
RESIDUALS = tuple(f.name for f in FIELDS if f.residual)
#: The arrays of :class:`PostureColumns` (its keywords, with ``residuals``), in JSON order.
COLUMNS = tuple(f.name for f in FIELDS if f.given and not f.residual)
_BY_NAME = {f.name: f for f in FIELDS}
_DERIVED = tuple(f for f in FIELDS if f.derive is not None)
_INTERVALS = tuple(f for f in FIELDS if f.kind == INTERVAL)
_TEXT = tuple(f.name for f in FIELDS if f.kind in (NUMBER, OPTIONAL))  # written as floats
_NUMBERS = frozenset(f.name for f in FIELDS if f.kind == NUMBER and not f.residual)


def last_iterate_record(values: dict[str, Any]) -> dict[str, Any]:
    """The JSON record of what a method returned at a posture without an answer: each of
    :data:`ANSWER` by muscle name (``cost`` a number), null where not finite."""
    def record(f: Field):
        value = np.asarray(values[f.name], dtype=float)
        return dict(zip(f.of, value.tolist(), strict=True)) if f.of else float(value)

    return {name: finite_json(record(_BY_NAME[name])) for name in ANSWER}


def _optional(v) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def _held(f: Field) -> Callable[[Any], Any]:
    """How :class:`PostureResult` holds a row of the column of ``f``: one number as a
    float, an optional one as None where not finite, a count as an int, a flag as a
    bool, a status as its :class:`Status`, an array as it is."""
    if f.kind == NUMBER and not f.of:
        return float
    holds: dict[str, Callable[[Any], Any]] = {OPTIONAL: _optional, COUNT: int, FLAG: bool, STATUS: STATUSES.__getitem__}
    return holds.get(f.kind, lambda v: v)


#: Each array of :data:`COLUMNS` with how a posture holds its row.
_HELD = {name: _held(_BY_NAME[name]) for name in COLUMNS}


def _finite(v) -> float | None:
    x = float(v)
    return x if math.isfinite(x) else None


def _with_columns(held: bool):
    """A decorator giving a class an annotation for each array of :data:`COLUMNS` after
    its first (``start`` or ``index``), for @dataclass to make fields of, and a property
    for each derived field, computed when asked for (as a posture holds it where
    ``held``): the fields are declared in FIELDS only."""
    def derived(f: Field) -> property:
        assert f.derive is not None
        derive, hold = f.derive, _held(f) if held else (lambda v: v)
        return property(lambda self: hold(derive(vars(self))), doc=f.label)

    def decorate(cls):
        first, *own = cls.__dict__.get("__annotations__", {}).items()
        cls.__annotations__ = {first[0]: first[1], **{name: "Any" for name in COLUMNS}, **dict(own)}
        for f in _DERIVED:
            setattr(cls, f.name, derived(f))
        return cls

    return decorate


@dataclass
@_with_columns(held=True)
class PostureResult:
    """The answer at one posture: each field of :data:`FIELDS` an attribute
    (``p.force_N``, ``p.cost``, ``p.kkt_point`` …). Arrays in MUSCLES order (β in
    BETA_MUSCLES order, NaN where unidentified: the muscle has no force); ``status`` a
    :class:`Status`; ``lower_bound`` a proven lower bound on the posture's optimum, or
    None (the certificate's, relaxfinger.certificate.certify); ``gap`` computed from it;
    ``beta_interval`` (4, 2) or None where the posture is not optimal; ``residuals`` a
    :class:`PostureResiduals`; ``certificate`` and ``diagnosis`` their records or None."""

    index: int
    residuals: PostureResiduals
    certificate: Certificate | None = None
    diagnosis: Diagnosis | None = None
    message: str = ""

    if TYPE_CHECKING:  # what a type checker cannot see: the fields of FIELDS (_with_columns)
        def __init__(self, **fields: Any) -> None: ...

        def __getattr__(self, name: str) -> Any: ...

    def __post_init__(self) -> None:
        """A posture without an answer has none (:meth:`_no_answer`)."""
        self._no_answer()

    def _no_answer(self) -> None:
        """A posture without an answer has none: its numbers of :data:`ANSWER` are NaN,
        and what the method returned there is its diagnosis's ``last_iterate``."""
        if self.status == Status.OPTIMAL:
            return
        values = {name: np.asarray(getattr(self, name), dtype=float) for name in ANSWER}
        if not any(np.isfinite(v).any() for v in values.values()):
            return
        if self.diagnosis is not None and self.diagnosis.last_iterate is None:
            self.diagnosis = dataclasses.replace(self.diagnosis, last_iterate=last_iterate_record(values))
        for name, v in values.items():
            setattr(self, name, np.full(v.shape, np.nan) if v.ndim else float("nan"))

    def value(self, f: Field) -> Any:
        """The posture's value of field ``f``."""
        return getattr(self.residuals, f.name) if f.residual else getattr(self, f.name)

    def to_json(self) -> dict[str, Any]:
        """The posture's record of the result JSON (docs/contract.md)."""
        out: dict[str, Any] = {}
        for f in FIELDS:
            if f.residual:
                out.setdefault("residuals", {})[f.json_key] = _finite(self.value(f))
            else:
                out[f.json_key] = self._json(f)
        return out

    def _json(self, f: Field) -> Any:
        v = self.value(f)
        if f.kind == OWN:
            return v.to_json() if isinstance(v, (Certificate, Diagnosis)) else v
        if f.kind == INTERVAL:
            return None if v is None else {m: [float(lo), float(hi)] for m, (lo, hi) in zip(f.of, v, strict=True)}
        if f.kind == NUMBER:
            return {m: _finite(x) for m, x in zip(f.of, v, strict=True)} if f.of else _finite(v)
        return v


@dataclass
@_with_columns(held=False)
class PostureColumns:
    """The answers at postures ``start`` … ``start + n − 1`` by column: one row per
    posture of each array of :data:`COLUMNS` (a field each) and of ``residuals`` (by
    name). ``status`` holds indices into STATUSES; ``lower_bound`` and ``beta_interval``
    are NaN where the posture has none; ``time_s`` may be None (not timed);
    ``diagnosis`` and ``method_cost`` only hold the postures that have one (by row);
    ``closed_by``, ``nodes``, ``reason`` the certificate's record, None when the
    certificate did not run."""

    start: int
    residuals: dict[str, np.ndarray]
    message: list[str]
    diagnosis: dict[int, Diagnosis] = field(default_factory=dict)
    tolerance: float | None = None
    closed_by: list | None = None
    nodes: np.ndarray | None = None
    reason: list | None = None
    method_cost: dict[int, float] = field(default_factory=dict)
    _text: dict | None = field(default=None, repr=False, compare=False)

    if TYPE_CHECKING:  # what a type checker cannot see: the columns of FIELDS (_with_columns)
        def __init__(self, **fields: Any) -> None: ...

        def __getattr__(self, name: str) -> Any: ...

    def __post_init__(self) -> None:
        """A posture without an answer has none (:meth:`_no_answer`)."""
        self.diagnosis = dict(self.diagnosis)
        self._no_answer()

    def _no_answer(self) -> None:
        """The rows of postures without an answer hold NaN in every number of
        :data:`ANSWER` (copies: the caller's arrays stay as they were); what the method
        returned there becomes the row's diagnosis's ``last_iterate``."""
        rows = np.flatnonzero(np.asarray(self.status) != 0)
        if rows.size == 0:
            return
        values = {name: np.array(getattr(self, name), dtype=float) for name in ANSWER}
        for k in rows.tolist():
            found = self.diagnosis.get(k)
            row = {name: v[k] for name, v in values.items()}
            if found is not None and found.last_iterate is None and any(np.isfinite(v).any() for v in row.values()):
                self.diagnosis[k] = dataclasses.replace(found, last_iterate=last_iterate_record(row))
        for name, v in values.items():
            v[rows] = np.nan
            setattr(self, name, v)

    def __len__(self) -> int:
        return int(self.status.shape[0])

    @property
    def optimal(self) -> np.ndarray:
        """(n,) whether each posture is optimal."""
        return self.status == 0

    def counts(self) -> dict[str, int]:
        """The number of postures of each status."""
        return {s.value: int(np.sum(self.status == i)) for i, s in enumerate(STATUSES)}

    def column(self, f: Field) -> np.ndarray | None:
        """Field ``f``'s column."""
        return self.residuals[f.name] if f.residual else getattr(self, f.name)

    def certificate(self, k: int) -> Certificate | None:
        """Row ``k``'s certificate record, or None."""
        if self.closed_by is None or self.reason is None or self.nodes is None or self.status[k] != 0:
            return None
        return Certificate(tolerance=self.tolerance, closed_by=self.closed_by[k], nodes=int(self.nodes[k]),
                           reason=self.reason[k] or "", method_cost=self.method_cost.get(k))

    def posture(self, k: int) -> PostureResult:
        """Row ``k`` as a :class:`PostureResult`."""
        values: dict[str, Any] = {name: None if (column := getattr(self, name)) is None else hold(column[k])
                                  for name, hold in _HELD.items()}  # None: a column not measured (time_s)
        for f in _INTERVALS:  # only where the posture is optimal
            if self.status[k] != 0 or not np.all(np.isfinite(values[f.name])):
                values[f.name] = None
        return PostureResult(
            index=self.start + k, residuals=PostureResiduals(**{r: float(self.residuals[r][k]) for r in RESIDUALS}),
            certificate=self.certificate(k), diagnosis=self.diagnosis.get(k), message=self.message[k], **values)

    # ----------------------------------------------------------------- text output

    def _tokens(self) -> dict[str, np.ndarray]:
        """The JSON text of every number (object arrays, one row per posture), made once
        for the document and the CSV alike."""
        if self._text is None:
            self._text = {name: _float_tokens(column) for name in _TEXT
                          if (column := self.column(_BY_NAME[name])) is not None}
        return self._text

    def release_text(self) -> None:
        """Forget the text of the numbers (once the chunk is written)."""
        self._text = None

    def _text_column(self, f: Field, tok: dict[str, np.ndarray]) -> np.ndarray:
        """Field ``f``'s JSON text, one row per posture."""
        n = len(self)
        if f.name in tok:
            return tok[f.name]
        if f.kind == OPTIONAL:  # no column: not measured
            return _object_column(["null"] * n)
        if f.kind == COUNT:
            return _object_column(str(int(i)) for i in getattr(self, f.name).tolist())
        if f.kind == FLAG:
            return np.where(getattr(self, f.name), "true", "false").astype(object)[:, None]
        if f.kind == STATUS:
            return _status_tokens(self.status)
        if f.kind == INTERVAL:
            return _object_column(_interval_blocks(self))
        return self._own_text(f.name)

    def _own_text(self, name: str) -> np.ndarray:
        """The JSON text of the index, the message, the certificate or the diagnosis."""
        n = len(self)
        if name == "index":
            return _object_column(str(self.start + k) for k in range(n))
        if name == "message":
            return _object_column(map(json.encoder.encode_basestring_ascii, self.message))
        records = (self.certificate(k) if name == "certificate" else self.diagnosis.get(k) for k in range(n))
        return _nested_column(_record(r) for r in records)

    def json_records(self) -> list[str]:
        """Each row's record as ``json.dumps(posture.to_json(), indent=2)`` writes it inside
        the result document's ``postures`` list (4 spaces in), built from the columns at
        once: the same bytes, without a dict per posture."""
        n = len(self)
        tok = self._tokens()
        table = [self._text_column(f, tok) for f in FIELDS]
        rows = np.concatenate([t.reshape(n, -1) for t in table], axis=1).tolist()
        return [_POSTURE_TEMPLATE % tuple(row) for row in rows]

    def csv_text(self) -> str:
        """The rows of the tidy CSV (:meth:`SolveResult.to_csv`) of these postures."""
        n = len(self)
        tok = self._tokens()
        words = np.array(STATUSES, dtype=object)[self.status][:, None]  # the status unquoted
        table = [_object_column(str(self.start + k) for k in range(n))]
        table += [words if f.kind == STATUS else self._text_column(f, tok) for f in CSV_FIELDS]
        values = np.concatenate([t.reshape(n, -1) for t in table], axis=1)
        values[values == "null"] = ""  # the CSV's empty value for a number that is not finite
        rows = np.empty((n, 2 * (values.shape[1] - 1)), dtype=object)  # each value after its posture's index
        rows[:, 0::2], rows[:, 1::2] = values[:, :1], values[:, 1:]
        return "".join(_CSV_TEMPLATE % tuple(row) for row in rows.tolist())


def _record(value: Certificate | Diagnosis | None) -> dict[str, Any] | None:
    return None if value is None else value.to_json()


def _object_column(values) -> np.ndarray:
    values = list(values)
    out = np.empty((len(values), 1), dtype=object)
    out[:, 0] = values
    return out


def _status_tokens(status) -> np.ndarray:
    return np.array([json.dumps(s) for s in STATUSES], dtype=object)[status][:, None]


def _float_tokens(values) -> np.ndarray:
    """JSON's text of each number (an object array of the same shape), ``null`` where
    it is not finite. Each distinct number is written once (a trajectory repeats many:
    silent muscles, constant moment arms, β at its bounds)."""
    arr = np.ascontiguousarray(values, dtype=float)
    bits, inverse = np.unique(arr.view(np.int64).ravel(), return_inverse=True)  # bits: 0.0 and -0.0 differ
    distinct = bits.view(np.float64)
    text = np.array(list(map(float.__repr__, distinct.tolist())), dtype=object)
    text[~np.isfinite(distinct)] = "null"
    return text[inverse].reshape(arr.shape)


def _nested(value) -> str:
    """A posture's dict-valued entry as it stands 6 spaces in, or null."""
    if value is None:
        return "null"
    return json_text(value).replace("\n", "\n      ")


def _nested_column(values) -> np.ndarray:
    """:func:`_nested` of each value as a column, each distinct value written once (the
    postures of a chunk mostly share one certificate record). A value's repr stands for
    it: two records of the same repr are the same JSON."""
    known: dict[str, str] = {}
    out = []
    for value in values:
        if value is None:
            out.append("null")
            continue
        key = repr(value)
        text = known.get(key)
        if text is None:
            text = known[key] = _nested(value)
        out.append(text)
    return _object_column(out)


def _interval_blocks(cols: PostureColumns) -> list[str]:
    """Each row's ``beta_interval`` text (null where the posture has none)."""
    iv = cols.beta_interval
    has = (cols.status == 0) & np.all(np.isfinite(iv.reshape(len(cols), -1)), axis=1)
    tokens = _float_tokens(iv[has]).reshape(-1, 8).tolist()
    out = ["null"] * len(cols)
    for k, row in zip(np.flatnonzero(has).tolist(), tokens, strict=True):
        out[k] = _INTERVAL_TEMPLATE % tuple(row)
    return out


def _templates() -> tuple[str, str, str]:
    """The text of a posture record, of its beta_interval and of its CSV rows, with a
    slot for each value in the order of :data:`FIELDS` (and of :data:`CSV_FIELDS`), made
    by json.dumps itself from a record of placeholders (so the layout is json's)."""
    slot = "\x00"
    record: dict[str, Any] = {}
    for f in FIELDS:
        value = {m: slot for m in f.of} if f.of and f.kind != INTERVAL else slot
        (record.setdefault("residuals", {}) if f.residual else record)[f.json_key] = value

    def template(obj, indent):
        text = json.dumps(obj, indent=2).replace("%", "%%").replace("\n", "\n" + " " * indent)
        return text.replace(json.dumps(slot), "%s")

    posture = " " * 4 + template(record, 4)
    interval = template({m: [slot, slot] for m in _BY_NAME["beta_interval"].of}, 6)
    columns = [(m, f.csv_name) for f in CSV_FIELDS for m in (f.of or ("",))]
    rows = "".join(f"%s,{m},{q},%s\n" for m, q in columns)  # the names hold no '%'
    return posture, interval, rows


_POSTURE_TEMPLATE, _INTERVAL_TEMPLATE, _CSV_TEMPLATE = _templates()


def concat_columns(chunks: list[PostureColumns]) -> PostureColumns:
    """One :class:`PostureColumns` of consecutive chunks (their rows in order)."""
    if len(chunks) == 1:
        return chunks[0]
    first = chunks[0]
    offsets = np.cumsum([0] + [len(c) for c in chunks])

    def cat(name):  # a column that one chunk does not have (time_s) the others do not either
        return None if getattr(first, name) is None else np.concatenate([getattr(c, name) for c in chunks])

    def by_row(name):
        return {int(off) + k: v for off, c in zip(offsets, chunks, strict=False) for k, v in getattr(c, name).items()}

    ran = all(c.closed_by is not None for c in chunks)
    closed_by = [s for c in chunks for s in c.closed_by or ()] if ran else None
    reason = [s for c in chunks for s in c.reason or ()] if ran else None
    return PostureColumns(
        start=first.start, **{name: cat(name) for name in COLUMNS},
        residuals={r: np.concatenate([c.residuals[r] for c in chunks]) for r in RESIDUALS},
        message=[m for c in chunks for m in c.message], diagnosis=by_row("diagnosis"), tolerance=first.tolerance,
        closed_by=closed_by, nodes=cat("nodes") if ran else None, reason=reason, method_cost=by_row("method_cost"))


class Postures(Sequence):
    """The postures of a result as a sequence of :class:`PostureResult`, each built when
    it is asked for from the columns of its chunk."""

    def __init__(self, chunks: list[PostureColumns]):
        self.chunks = list(chunks)
        self._starts = [c.start for c in self.chunks]
        self._n = sum(len(c) for c in self.chunks)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(self._n))]
        k = int(k)
        if k < 0:
            k += self._n
        if not 0 <= k < self._n:
            raise IndexError("posture index out of range")
        c = bisect.bisect_right(self._starts, self._starts[0] + k) - 1
        chunk = self.chunks[c]
        return chunk.posture(self._starts[0] + k - chunk.start)

    def __iter__(self):
        for chunk in self.chunks:
            for k in range(len(chunk)):
                yield chunk.posture(k)

    def __repr__(self) -> str:
        return f"<{self._n} postures in {len(self.chunks)} chunk(s)>"


@dataclass
class SolveResult:
    """A method's validated answers for every posture of a problem, like
    ``scipy.optimize.OptimizeResult`` but per posture: ``status`` and ``message`` come
    from relaxfinger's own checks, not from the solver. ``postures`` is a sequence of
    :class:`PostureResult` (built on access from the columns, :class:`Postures`).

    ``certificate_time_s`` the time of the checks and the certificate,
    ``validation_time_s`` of everything after the method (both None where not timed);
    ``multistart`` every run of a multistart direct NLP, per posture, and
    ``multistart_summary`` their spread (:func:`relaxfinger.pipeline.multistart_summary`),
    None without multistart. Each is a top-level key of the JSON where it is not None."""

    problem: str
    method: str
    qp_solver: str | None
    postures: Sequence[PostureResult]
    time_s: float
    options: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    trace: list | None = None
    certificate_time_s: float | None = None
    multistart: list[list[dict[str, Any]]] | None = None
    multistart_summary: list[dict[str, Any]] | None = None
    validation_time_s: float | None = None
    #: Where the moment arms came from: ``{"kind", "source", "fmax_from"}`` (docs/models.md).
    geometry: dict[str, str] | None = None

    @property
    def chunks(self) -> list[PostureColumns] | None:
        """The columns of the answers, chunk by chunk (None for a plain list of postures)."""
        return self.postures.chunks if isinstance(self.postures, Postures) else None

    @property
    def counts(self) -> dict[str, int]:
        """The number of postures of each status (by its JSON word)."""
        if self.chunks is not None:
            total = {s.value: 0 for s in STATUSES}
            for c in self.chunks:
                for s, v in c.counts().items():
                    total[s] += v
            return total
        return {s.value: sum(p.status == s for p in self.postures) for s in STATUSES}

    @property
    def all_optimal(self) -> bool:
        """Whether every posture is optimal."""
        c = self.counts
        return c["optimal"] == len(self.postures)

    def statuses(self) -> np.ndarray:
        """(n,) each posture's status, an index into STATUSES."""
        if self.chunks is not None:
            return np.concatenate([c.status for c in self.chunks])
        return np.array([STATUSES.index(p.status) for p in self.postures], dtype=np.int8)

    def residual(self, name: str) -> np.ndarray:
        """(n,) one residual of relaxfinger's checks (``equilibrium_Nm``, ``hill_N``, ``bounds``)."""
        if self.chunks is not None:
            return np.concatenate([c.residuals[name] for c in self.chunks])
        return np.array([getattr(p.residuals, name) for p in self.postures], dtype=float)

    def array(self, name: str) -> np.ndarray:
        """Stack a per-posture quantity, e.g. ``array("force_N")`` → (n, 6)."""
        if self.chunks is not None and name in _NUMBERS:
            return np.concatenate([getattr(c, name) for c in self.chunks]).astype(float)
        return np.array([getattr(p, name) for p in self.postures])

    def to_json(self) -> dict[str, Any]:
        """The result document (docs/contract.md), as a dict."""
        doc = self.json_head()
        doc["postures"] = [p.to_json() for p in self.postures]
        doc.update(self.json_tail())
        return doc

    def json_head(self) -> dict[str, Any]:
        """The keys of the document before ``postures``."""
        return document_head(self.problem, self.method, self.qp_solver, self.geometry)

    def json_tail(self) -> dict[str, Any]:
        """The keys of the document after ``postures``."""
        doc = {
            "summary": {"n": len(self.postures), **self.counts, "time_s": self.time_s},
            "environment": environment(),
            "options": {k: _json_value(v) for k, v in self.options.items()},
            "warnings": list(self.warnings),
        }
        for key in ("certificate_time_s", "multistart", "multistart_summary", "validation_time_s"):
            if getattr(self, key) is not None:
                doc[key] = getattr(self, key)
        return doc

    def to_csv(self) -> str:
        """Tidy CSV: one row per (posture, muscle, quantity) with its value; posture-wide
        quantities (cost, residuals) have an empty muscle."""
        if self.chunks is not None:
            return CSV_HEADER + "".join(c.csv_text() for c in self.chunks)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["posture", "muscle", "quantity", "value"])
        for p in self.postures:
            for f in CSV_FIELDS:
                value = p.value(f)
                for m, v in zip(f.of, value, strict=True) if f.of else [("", value)]:
                    w.writerow([p.index, m, f.csv_name, v if f.kind == STATUS else format_number(v)])
        return buf.getvalue()


CSV_HEADER = "posture,muscle,quantity,value\n"


def document_head(problem: str, method: str, qp_solver: str | None,
                  geometry: dict[str, str] | None = None) -> dict[str, Any]:
    """The keys of the result document before ``postures``, known before the solve."""
    head: dict[str, Any] = {"problem": problem, "method": method, "qp_solver": qp_solver,
                            "relaxfinger_version": __version__}
    if geometry is not None:
        head["geometry"] = dict(geometry)
    return head


def _json_value(v):
    """Options as JSON allows them: non-finite numbers as strings ("inf")."""
    if isinstance(v, float) and not np.isfinite(v):
        return str(v)
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    return v


def finite_json(value):
    """``value`` as strict JSON can hold it: every float that is not finite (a Python or
    numpy float) as None (null), numpy scalars and arrays as Python numbers and lists,
    tuples as lists, through dicts and lists; anything else as it is."""
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return finite_json(value.tolist())
    if isinstance(value, np.generic):  # numpy integers and booleans
        return value.item()
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    return value


def json_text(doc, indent: int | None = 2) -> str:
    """``doc`` as strict JSON text: non-finite numbers as null (:func:`finite_json`),
    written with ``allow_nan=False`` so that no NaN or Infinity can reach a file. Every
    JSON document relaxfinger writes goes through here."""
    return json.dumps(finite_json(doc), indent=indent, allow_nan=False)


def format_number(v, digits: int | None = None, missing: str = "") -> str:
    """``v`` to ``digits`` significant digits (``None``: every digit, as Python writes it
    back exactly), or ``missing`` when it is None or not finite: empty in a CSV (the
    tidy CSV here, the sweep's tables), a dash in a report's tables."""
    if v is None or not math.isfinite(float(v)):
        return missing
    return repr(float(v)) if digits is None else f"{v:.{digits}g}"
