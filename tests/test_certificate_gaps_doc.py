"""The near-capacity rows of benchmarks/README.md's certificate table and the figures
docs/method.md §6.5 quotes from them are what ``python benchmarks/certificate_gaps.py``
gives (the same seeded sets, solved in process). Counts, gaps, stages and node counts do
not depend on the machine; the times are not checked."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from test_certificate import near_capacity_problem
from test_doc_numbers import _NUMBER, assert_printed, find, table_rows

from relaxfinger.model.muscle import max_force_ratio
from relaxfinger.model.params import DEFAULT, MUSCLES
from relaxfinger.pipeline import solve

# 500 near-capacity postures solved and certified once for the whole file (seconds).
pytestmark = [pytest.mark.slow, pytest.mark.machine]

B = "benchmarks/README.md"
M = "docs/method.md"
SETS = {"near capacity 90–99 % (seed 6)": (6, 300, 0.90, 0.99),
        "near capacity 99–99.9 % (seed 7)": (7, 200, 0.99, 0.999)}


@pytest.fixture(scope="module")
def near_capacity_docs():
    """benchmarks/certificate_gaps.py's two near-capacity sets, as result JSON."""
    return {name: solve(near_capacity_problem(*args)).to_json() for name, args in SETS.items()}


def _closed_by(doc):
    return Counter(p["certificate"]["closed_by"] if p["certificate"] else None for p in doc["postures"])


def test_near_capacity_rows_of_the_benchmark_table(near_capacity_docs):
    rows = [r for r in table_rows(B, "| set | postures | optimal | largest gap") if r[0] in SETS]
    assert [r[0] for r in rows] == list(SETS)
    for r in rows:
        ps = near_capacity_docs[r[0]]["postures"]
        gaps = [p["gap"] for p in ps]
        assert int(r[1]) == len(ps) and int(r[2]) == sum(p["status"] == "optimal" for p in ps)
        assert_printed(r[3], max(gaps), r[0])
        assert int(r[4]) == sum(g > 1e-6 for g in gaps)
        assert r[5] == ", ".join(f"{k}: {v}" for k, v in _closed_by(near_capacity_docs[r[0]]).items())
        assert int(r[6]) == sum(bool(p["certificate"] and p["certificate"].get("improved")) for p in ps)


def _left_with_a_gap(doc):
    return [p for p in doc["postures"] if p["certificate"] and p["certificate"].get("reason")]


def test_no_posture_left_with_a_gap(near_capacity_docs):
    """No posture keeps a gap; docs/method.md §6.5 names the two that used to need the
    search, with LU on its passive branch in the answer, and how they close."""
    assert not [p for doc in near_capacity_docs.values() for p in _left_with_a_gap(doc)]
    assert "No posture is left with a gap" in open(M, encoding="utf-8").read()
    doc6, doc7 = near_capacity_docs.values()
    (k6,) = find(M, r"posture (\d+) of seed 6, where that answer is a\s+local optimum, is refined")
    p6 = doc6["postures"][int(k6)]
    assert p6["certificate"]["closed_by"] == "refinement" and p6["certificate"]["improved"]
    assert p6["activation"]["LU"] == pytest.approx(1.0, abs=1e-6)
    k, lu, nodes = find(M, r"posture (\d+) of seed 7 \(UI and\s+EDC within 10⁻⁸ of their capacity, "
                           r"LU at (\d\.\d+) Fmax on "
                           r"its passive branch\) closes after\s+(\d+) nodes")
    p = doc7["postures"][int(k)]
    assert p["certificate"]["closed_by"] == "branch and bound" and p["certificate"]["nodes"] == int(nodes)
    cap = max_force_ratio(DEFAULT)
    ratio = {m: p["force_N"][m] / DEFAULT.fmax[i] for i, m in enumerate(MUSCLES)}
    for m in ("UI", "EDC"):
        assert 0 <= 1 - ratio[m] / cap[MUSCLES.index(m)] <= 1e-8, m
    assert_printed(lu, ratio["LU"], "LU")
    assert ratio["LU"] > 1.0014  # above LU's peak force 1.0013 (docs/method.md §4)


def test_method_md_near_capacity_counts(near_capacity_docs):
    d6, n6, g6, d7, n7 = find(M, rf"most postures still close by the dual bound: (\d+) of\s+(\d+) "
                                 rf"\(seed 6; the other by "
                                 rf"the refinement, largest gap ({_NUMBER})\) and (\d+) of (\d+)\s+"
                                 rf"\(seed 7; the other by "
                                 rf"the branch and bound\)")
    doc6, doc7 = near_capacity_docs.values()
    assert (int(d6), int(n6)) == (_closed_by(doc6)["dual"], len(doc6["postures"]))
    assert _closed_by(doc6) == Counter({"dual": int(d6), "refinement": int(n6) - int(d6)})
    assert _closed_by(doc7) == Counter({"dual": int(d7), "branch and bound": int(n7) - int(d7)})
    assert_printed(g6, max(p["gap"] for p in doc6["postures"]))
    assert (int(d7), int(n7)) == (_closed_by(doc7)["dual"], len(doc7["postures"]))
    assert np.isfinite([p["gap"] for p in doc7["postures"]]).all()
