"""One honest result type for every method: what was found, whether relaxfinger's own
checks passed, and why not where they did not (docs/contract.md, result JSON).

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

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
             if not reproduces(_number(a.get(key)), _number(b.get(key)))]
    if not reproduces(_number(a.get("gap")), _number(b.get("gap")), rtol=0.0):
        found.append(f"gap {a.get('gap')!r} vs {b.get('gap')!r}")
    for key in REPRODUCED:
        found += [f"{key}.{m} {v!r} vs {b[key].get(m)!r}" for m, v in (a.get(key) or {}).items()
                  if not reproduces(_number(v), _number(b[key].get(m)))]
    spans, others = a.get("beta_interval") or {}, b.get("beta_interval") or {}
    for m, beta in (a.get("beta") or {}).items():
        span, other, mine = _numbers(spans.get(m)), _numbers(others.get(m)), _number(b["beta"].get(m))
        if not reproduces(span, other, 0.0, INTERVAL_ATOL):
            found.append(f"beta_interval.{m} {spans.get(m)!r} vs {others.get(m)!r}")
        if beta is None or np.isnan(mine):  # a muscle without force: β is not an answer
            inside = beta is None and np.isnan(mine)
        elif np.all(np.isfinite(span)):
            inside = span[0] - INTERVAL_ATOL <= mine <= span[1] + INTERVAL_ATOL
        else:  # no interval: β itself is compared
            inside = reproduces(_number(beta), mine)
        if not inside:
            found.append(f"beta.{m} {mine!r} against {beta!r} in {spans.get(m)!r}")
    return found


def _numbers(span) -> np.ndarray:
    """A β interval of the JSON as two numbers, NaN where absent."""
    return np.array([np.nan, np.nan]) if span is None else np.array([_number(v) for v in span])


def _number(value) -> float:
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


@dataclass
class PostureResult:
    """The answer at one posture. Arrays in MUSCLES order (β in BETA_MUSCLES order, NaN
    where unidentified: the muscle has no force). ``cost`` is the paper's cost;
    ``lower_bound`` a proven lower bound on the posture's optimum, or None (the
    certificate's, relaxfinger.certificate.certify); ``kkt_point`` whether the method
    proved the answer a KKT point of the lifted problem (the JSON's ``certified_kkt``)."""

    index: int
    status: Status
    angles_rad: np.ndarray
    mext_Nm: np.ndarray
    moment_arms_m: np.ndarray
    force_N: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    length_change_m: np.ndarray
    neural_activation: np.ndarray
    beta: np.ndarray
    cost: float
    residuals: PostureResiduals
    iterations: int
    time_s: float | None
    lower_bound: float | None = None
    kkt_point: bool = False
    diagnosis: Diagnosis | None = None
    message: str = ""
    #: (4, 2): [min, max] of each β over all optimal solutions (the β that balance the
    #: load at the optimal forces), or None where the posture is not optimal.
    beta_interval: np.ndarray | None = None
    #: How the lower bound was reached, or None where the certificate did not run.
    certificate: Certificate | None = None

    def __post_init__(self) -> None:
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

    @property
    def gap(self) -> float | None:
        """(cost − lower bound) / cost, the proven relative distance to the global
        optimum; None without a bound or a positive finite cost."""
        if self.lower_bound is None or not np.isfinite(self.cost) or self.cost <= 0:
            return None
        return float((self.cost - self.lower_bound) / self.cost)

    def to_json(self) -> dict[str, Any]:
        """The posture's record of the result JSON (docs/contract.md)."""

        def by(names, values):
            return {n: (None if not np.isfinite(v) else float(v)) for n, v in zip(names, values, strict=True)}

        return {
            "index": self.index,
            "status": self.status,
            "angles_rad": by(JOINTS, self.angles_rad),
            "mext_Nm": by(JOINTS, self.mext_Nm),
            "moment_arms_m": by(MOMENT_ARMS, self.moment_arms_m),
            "beta": by(BETA_MUSCLES, self.beta),
            "beta_interval": None if self.beta_interval is None else
            {m: [float(lo), float(hi)] for m, (lo, hi) in zip(BETA_MUSCLES, self.beta_interval, strict=True)},
            "force_N": by(MUSCLES, self.force_N),
            "activation": by(MUSCLES, self.activation),
            "strain": by(MUSCLES, self.strain),
            "length_change_m": by(MUSCLES, self.length_change_m),
            "neural_activation": by(MUSCLES, self.neural_activation),
            "cost": None if not np.isfinite(self.cost) else float(self.cost),
            "lower_bound": self.lower_bound,
            "gap": self.gap,
            "certified_kkt": bool(self.kkt_point),
            "certificate": None if self.certificate is None else self.certificate.to_json(),
            "residuals": self.residuals.to_json(),
            "iterations": int(self.iterations),
            "time_s": self.time_s,
            "diagnosis": None if self.diagnosis is None else self.diagnosis.to_json(),
            "message": self.message,
        }


#: The per-muscle (and per-joint, per-arm, per-β) arrays of a posture, with their names.
VECTORS = (("angles_rad", JOINTS), ("mext_Nm", JOINTS), ("moment_arms_m", MOMENT_ARMS), ("beta", BETA_MUSCLES),
           ("force_N", MUSCLES), ("activation", MUSCLES), ("strain", MUSCLES), ("length_change_m", MUSCLES),
           ("neural_activation", MUSCLES))
#: The numbers of a posture that are its answer: NaN (null in the JSON, empty in the
#: CSVs, NaN in the .sto files) at a posture without an answer, whatever the method
#: returned there (kept, for the diagnosis, as ``last_iterate``).
ANSWER = ("force_N", "activation", "strain", "length_change_m", "neural_activation", "beta", "cost")


def last_iterate_record(values: dict[str, Any]) -> dict[str, Any]:
    """The JSON record of what a method returned at a posture without an answer: each of
    :data:`ANSWER` by muscle name (``cost`` a number), null where not finite."""
    names = dict(VECTORS)
    return {name: finite_json(float(values[name]) if name == "cost" else
                              dict(zip(names[name], np.asarray(values[name], dtype=float).tolist(), strict=True)))
            for name in ANSWER}


#: The residuals of relaxfinger's checks, in the order of a posture's ``residuals``.
RESIDUALS = ("equilibrium_Nm", "hill_N", "bounds")
#: Quantities of the tidy CSV, in its row order.
CSV_QUANTITIES = ("force_N", "activation", "strain", "length_change_m", "neural_activation")


@dataclass
class PostureColumns:
    """The answers at postures ``start`` … ``start + n − 1`` by column: one row per
    posture of each array (the fields of :class:`PostureResult`). ``status`` holds
    indices into STATUSES, ``kkt_point`` the method's KKT flags; ``lower_bound`` and ``beta_interval`` are NaN where the
    posture has none; ``diagnosis`` and ``method_cost`` only hold the postures that have
    one (by row); ``closed_by``, ``nodes``, ``reason`` the certificate's record, None when
    the certificate did not run."""

    start: int
    angles_rad: np.ndarray
    mext_Nm: np.ndarray
    moment_arms_m: np.ndarray
    force_N: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    length_change_m: np.ndarray
    neural_activation: np.ndarray
    beta: np.ndarray
    cost: np.ndarray
    residuals: dict[str, np.ndarray]
    iterations: np.ndarray
    time_s: np.ndarray | None
    status: np.ndarray
    kkt_point: np.ndarray
    lower_bound: np.ndarray
    beta_interval: np.ndarray
    message: list[str]
    diagnosis: dict[int, Diagnosis] = field(default_factory=dict)
    tolerance: float | None = None
    closed_by: list | None = None
    nodes: np.ndarray | None = None
    reason: list | None = None
    method_cost: dict[int, float] = field(default_factory=dict)
    _text: dict | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        """The rows of postures without an answer hold NaN in every number of
        :data:`ANSWER` (copies: the caller's arrays stay as they were); what the method
        returned there becomes the row's diagnosis's ``last_iterate``."""
        rows = np.flatnonzero(np.asarray(self.status) != 0)
        if rows.size == 0:
            return
        values = {name: np.array(getattr(self, name), dtype=float) for name in ANSWER}
        self.diagnosis = dict(self.diagnosis)
        for k in rows.tolist():
            found = self.diagnosis.get(k)
            row = {name: v[k] for name, v in values.items()}
            if found is not None and found.last_iterate is None and any(np.isfinite(v).any() for v in row.values()):
                self.diagnosis[k] = dataclasses.replace(found, last_iterate=last_iterate_record(row))
        for name, v in values.items():
            v[rows] = np.nan
            setattr(self, name, v)

    def __len__(self) -> int:
        return int(self.cost.shape[0])

    @property
    def optimal(self) -> np.ndarray:
        """(n,) whether each posture is optimal."""
        return self.status == 0

    def counts(self) -> dict[str, int]:
        """The number of postures of each status."""
        return {s.value: int(np.sum(self.status == i)) for i, s in enumerate(STATUSES)}

    def certificate(self, k: int) -> Certificate | None:
        """Row ``k``'s certificate record, or None."""
        if self.closed_by is None or self.reason is None or self.nodes is None or self.status[k] != 0:
            return None
        return Certificate(tolerance=self.tolerance, closed_by=self.closed_by[k], nodes=int(self.nodes[k]),
                           reason=self.reason[k] or "", method_cost=self.method_cost.get(k))

    def posture(self, k: int) -> PostureResult:
        """Row ``k`` as a :class:`PostureResult`."""
        ok = self.status[k] == 0
        interval = self.beta_interval[k]
        lower = self.lower_bound[k]
        return PostureResult(
            index=self.start + k, status=STATUSES[self.status[k]], angles_rad=self.angles_rad[k],
            mext_Nm=self.mext_Nm[k], moment_arms_m=self.moment_arms_m[k], force_N=self.force_N[k],
            activation=self.activation[k], strain=self.strain[k], length_change_m=self.length_change_m[k],
            neural_activation=self.neural_activation[k], beta=self.beta[k], cost=float(self.cost[k]),
            residuals=PostureResiduals(**{name: float(self.residuals[name][k]) for name in RESIDUALS}),
            iterations=int(self.iterations[k]), time_s=None if self.time_s is None else float(self.time_s[k]),
            kkt_point=bool(self.kkt_point[k]), diagnosis=self.diagnosis.get(k), message=self.message[k],
            beta_interval=interval if ok and np.all(np.isfinite(interval)) else None,
            lower_bound=float(lower) if np.isfinite(lower) else None, certificate=self.certificate(k))

    def gap(self) -> np.ndarray:
        """(n,) the proven relative gap, NaN where :attr:`PostureResult.gap` is None."""
        with np.errstate(invalid="ignore", divide="ignore"):
            g = (self.cost - self.lower_bound) / self.cost
        return np.where(np.isfinite(self.lower_bound) & np.isfinite(self.cost) & (self.cost > 0), g, np.nan)

    # ----------------------------------------------------------------- text output

    def _tokens(self) -> dict[str, np.ndarray]:
        """The JSON text of every number (object arrays, one row per posture), made once
        for the document and the CSV alike."""
        if self._text is None:
            self._text = {name: _float_tokens(getattr(self, name)) for name, _ in VECTORS}
            self._text.update({name: _float_tokens(self.residuals[name]) for name in RESIDUALS})
            self._text.update(cost=_float_tokens(self.cost), lower_bound=_float_tokens(self.lower_bound),
                              gap=_float_tokens(self.gap()))
        return self._text

    def release_text(self) -> None:
        """Forget the text of the numbers (once the chunk is written)."""
        self._text = None

    def json_records(self) -> list[str]:
        """Each row's record as ``json.dumps(posture.to_json(), indent=2)`` writes it inside
        the result document's ``postures`` list (4 spaces in), built from the columns at
        once: the same bytes, without a dict per posture."""
        n = len(self)
        tok = self._tokens()
        enc = json.encoder.encode_basestring_ascii
        column = _object_column
        table = [column(str(self.start + k) for k in range(n)), _status_tokens(self.status)]
        table += [tok[name] for name, _ in VECTORS[:4]] + [column(_interval_blocks(self))]
        table += [tok[name] for name, _ in VECTORS[4:]]
        table += [tok["cost"], tok["lower_bound"], tok["gap"],
                  np.where(self.kkt_point, "true", "false").astype(object)[:, None],
                  _nested_column(_record(self.certificate(k)) for k in range(n))]
        table += [tok[name] for name in RESIDUALS]
        table += [column(str(int(i)) for i in self.iterations.tolist()),
                  column(["null"] * n) if self.time_s is None else _float_tokens(self.time_s),
                  _nested_column(_record(self.diagnosis.get(k)) for k in range(n)), column(map(enc, self.message))]
        rows = np.concatenate([t.reshape(n, -1) for t in table], axis=1).tolist()
        return [_POSTURE_TEMPLATE % tuple(row) for row in rows]

    def csv_text(self) -> str:
        """The rows of the tidy CSV (:meth:`SolveResult.to_csv`) of these postures."""
        n = len(self)
        tok = self._tokens()
        table = [_object_column(str(self.start + k) for k in range(n))]
        table += [tok[q] for q in CSV_QUANTITIES] + [tok["beta"], tok["cost"]] + [tok[r] for r in RESIDUALS]
        table.append(np.array(STATUSES, dtype=object)[self.status][:, None])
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
    slot for each value, made by json.dumps itself from a record of placeholders (so the
    layout is json's)."""
    slot = "\x00"

    def vec(names):
        return {n: slot for n in names}

    record = {"index": slot, "status": slot}
    for name, names in VECTORS[:4]:
        record[name] = vec(names)
    record["beta_interval"] = slot
    for name, names in VECTORS[4:]:
        record[name] = vec(names)
    record.update({"cost": slot, "lower_bound": slot, "gap": slot, "certified_kkt": slot, "certificate": slot,
                   "residuals": vec(RESIDUALS), "iterations": slot, "time_s": slot, "diagnosis": slot,
                   "message": slot})

    def template(obj, indent):
        text = json.dumps(obj, indent=2).replace("%", "%%").replace("\n", "\n" + " " * indent)
        return text.replace(json.dumps(slot), "%s")

    posture = " " * 4 + template(record, 4)
    interval = template({m: [slot, slot] for m in BETA_MUSCLES}, 6)
    columns = [(m, q) for q in CSV_QUANTITIES for m in MUSCLES] + [(m, "beta") for m in BETA_MUSCLES]
    columns += [("", "cost")] + [("", f"residual_{r}") for r in RESIDUALS] + [("", "status")]
    rows = "".join(f"%s,{m},{q},%s\n" for m, q in columns)  # the names hold no '%'
    return posture, interval, rows


_POSTURE_TEMPLATE, _INTERVAL_TEMPLATE, _CSV_TEMPLATE = _templates()


def concat_columns(chunks: list[PostureColumns]) -> PostureColumns:
    """One :class:`PostureColumns` of consecutive chunks (their rows in order)."""
    if len(chunks) == 1:
        return chunks[0]
    first = chunks[0]
    offsets = np.cumsum([0] + [len(c) for c in chunks])

    def cat(name):
        return np.concatenate([getattr(c, name) for c in chunks])

    def by_row(name):
        return {int(off) + k: v for off, c in zip(offsets, chunks, strict=False) for k, v in getattr(c, name).items()}

    ran = all(c.closed_by is not None for c in chunks)
    closed_by = [s for c in chunks for s in c.closed_by or ()] if ran else None
    reason = [s for c in chunks for s in c.reason or ()] if ran else None
    return PostureColumns(
        start=first.start, **{name: cat(name) for name, _ in VECTORS}, cost=cat("cost"),
        residuals={r: np.concatenate([c.residuals[r] for c in chunks]) for r in RESIDUALS},
        iterations=cat("iterations"), time_s=None if first.time_s is None else cat("time_s"), status=cat("status"),
        kkt_point=cat("kkt_point"), lower_bound=cat("lower_bound"), beta_interval=cat("beta_interval"),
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
        if self.chunks is not None and (name in dict(VECTORS) or name == "cost"):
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
            for q in CSV_QUANTITIES:
                for m, v in zip(MUSCLES, getattr(p, q), strict=True):
                    w.writerow([p.index, m, q, format_number(v)])
            for m, v in zip(BETA_MUSCLES, p.beta, strict=True):
                w.writerow([p.index, m, "beta", format_number(v)])
            w.writerow([p.index, "", "cost", format_number(p.cost)])
            for k, v in p.residuals.items():
                w.writerow([p.index, "", f"residual_{k}", format_number(v)])
            w.writerow([p.index, "", "status", p.status])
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
