"""The numbers the documentation quotes are the numbers the commands give.

Each check finds a sentence or table of a Markdown file by its words, reads the numbers
printed there, re-runs the command the document names (as the equivalent library call, in
process) and compares, to the digits printed (and the reproducibility contract's relative
tolerance, docs/contract.md). If the code changes an answer or someone
edits a number, the check fails; if the sentence is reworded, the check fails too, and
must be moved with it. Times depend on the machine and are not checked here; counts,
costs, bounds and gaps do not.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.certificate.bounds import quadratic_floor
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.direct_nlp import posture_nlp
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.methods.base import NlpOptions, Options
from relaxfinger.model.activation import neural_from_activation
from relaxfinger.model.muscle import hill_force, max_force_ratio
from relaxfinger.model.params import BETA_MUSCLES, DEFAULT, MUSCLES
from relaxfinger.pipeline import solve
from relaxfinger.render.report import PAPER_TABLE2
from relaxfinger.results import REPRODUCE_RTOL

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

# --------------------------------------------------------------------------- reading numbers

_SUPERSCRIPT = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")
_NUMBER = r"[−+-]?\d+(?:\.\d+)?(?:\s*×\s*10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+|e[−+-]?\d+)?"


def text(rel: str) -> str:
    return (ROOT / rel).read_text(encoding="utf-8")


def find(rel: str, pattern: str, flags=re.S, loose: bool = True) -> tuple[str, ...]:
    """The groups of ``pattern`` in the document. With ``loose``, a space in the pattern
    matches any run of whitespace, so that reflowed lines still match."""
    rx = re.sub(r"(?<!\\) ", r"\\s+", pattern) if loose else pattern
    m = re.search(rx, text(rel), flags)
    assert m, f"{rel}: the passage /{pattern}/ is gone; move its check with it"
    return m.groups()


def printed(s: str) -> tuple[float, float]:
    """(value, half a unit of the last digit printed) of '2.79455 × 10⁻⁶', '9.1e-11',
    '−0.808', '0.0000678'."""
    s = s.strip().replace("−", "-").replace("+", "")
    exp = 0
    if re.fullmatch(r"10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+", s):  # a bare power of ten, '10⁻¹³'
        return 10.0 ** int(s[2:].translate(_SUPERSCRIPT)), 0.0
    m = re.fullmatch(r"(.*?)\s*×\s*10([⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)", s)
    if m:
        s, exp = m.group(1), int(m.group(2).translate(_SUPERSCRIPT))
    elif "e" in s:
        s, e = s.split("e")
        exp = int(e)
    decimals = len(s.split(".")[1]) if "." in s else 0
    return float(s) * 10.0**exp, 0.5 * 10.0 ** (exp - decimals)


def assert_printed(s: str, value: float, what: str = "") -> None:
    v, half = printed(s)
    if v == 0 and "." not in s and "e" not in s:  # a bare "0": exactly zero
        assert abs(value) <= 1e-12, f"{what}: printed 0, computed {value!r}"
        return
    # Half a unit of the last digit printed, widened by what another machine may change
    # (the reproducibility contract): a value on the edge of rounding stays accepted.
    assert abs(value - v) <= half * (1 + 1e-9) + REPRODUCE_RTOL * abs(value), f"{what}: printed {s}, computed {value!r}"


def numbers(s: str) -> list[str]:
    return re.findall(_NUMBER, s)


def table_rows(rel: str, header_words: str) -> list[list[str]]:
    """The rows (cells stripped) of the first Markdown table after a line containing
    ``header_words``."""
    lines = text(rel).splitlines()
    start = next((i for i, ln in enumerate(lines) if header_words in ln), None)
    assert start is not None, f"{rel}: no line with {header_words!r}"
    rows, inside = [], False
    for ln in lines[start if lines[start].startswith("|") else start + 1:]:
        if ln.startswith("|"):
            inside = True
            cells = [c.strip() for c in ln.strip().strip("|").split("|")]
            if not set("".join(cells)) <= set("-: "):
                rows.append(cells)
        elif inside:
            break
    return rows[1:]  # without the header row


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# --------------------------------------------------------------------------- the runs


@pytest.fixture(scope="module")
def table2():
    return load_problem(PROBLEMS / "table2.toml")


@pytest.fixture(scope="module")
def t2(table2):
    """The result document of ``relaxfinger solve problems/table2.toml --json -``."""
    return solve(table2).to_json()


@pytest.fixture(scope="module")
def t2_slsqp(table2):
    """The result document of ``relaxfinger solve problems/table2.toml --method slsqp --starts 20 --json -``."""
    return solve(table2, "slsqp", Options(nlp=NlpOptions(starts=20, seed=0))).to_json()


@pytest.fixture(scope="module")
def closing():
    """The result document of ``relaxfinger solve problems/closing_opening.toml --json -``."""
    return solve(load_problem(PROBLEMS / "closing_opening.toml")).to_json()


@pytest.fixture(scope="module")
def random200():
    """benchmarks/certificate_gaps.py: random submaximal loads, seed 1, 200 postures."""
    from test_bounds import random_problem
    return solve(random_problem(1, 200)).to_json()


def _posture(doc):
    return doc["postures"][0]


# --------------------------------------------------------------------------- docs/table2.md

T2 = "docs/table2.md"


def test_table2_moment_arms(t2):
    (sentence,) = find(T2, r"shows the moment arms at this posture \(mm\):(.*?)\.\n")
    order = ["FDP/DIP", "TE/DIP", "FDP/PIP", "FDS/PIP", "ES/PIP", "RB/PIP", "UB/PIP",
             "FDP/MCP", "FDS/MCP", "LU/MCP", "RI/MCP", "UI/MCP", "EDC/MCP"]
    values = numbers(sentence)
    assert len(values) == 13
    arms = _posture(t2)["moment_arms_m"]
    for name, s in zip(order, values, strict=True):
        assert_printed(s, arms[name] * 1e3, name)


def test_table2_answer_beside_the_papers(t2):
    p = _posture(t2)
    rows = table_rows(T2, "### Forces, activations, strains, neural activations")
    assert [r[0] for r in rows] == list(MUSCLES)
    paper_u = dict(zip(MUSCLES, (0.0, 0.0028, 0.0007, 0.0, 0.0070, 0.0030), strict=True))
    for r in rows:
        m = r[0]
        assert_printed(r[2], p["force_N"][m], f"F {m}")
        assert_printed(r[4], p["activation"][m], f"a {m}")
        assert_printed(r[6], p["strain"][m], f"ε {m}")
        assert_printed(r[7], p["length_change_m"][m] * 1e6, f"Δl {m}")
        assert_printed(r[9], p["neural_activation"][m], f"u {m}")
        # The paper's columns are the printed Table 2 the report sets beside ours.
        assert printed(r[1])[0] == pytest.approx(PAPER_TABLE2["force_N"][m], abs=1e-12)
        assert printed(r[8])[0] == pytest.approx(PAPER_TABLE2["neural_activation"][m], abs=1e-12)
        assert PAPER_TABLE2["neural_activation"][m] == paper_u[m]
    assert p["status"] == "optimal" and p["certified_kkt"] is True


def test_table2_beta(t2):
    p = _posture(t2)
    ours = next(r for r in table_rows(T2, "### Coefficients of the extensor mechanism") if r[0] == "ours")
    for m, cell in zip(BETA_MUSCLES, ours[1:], strict=True):
        value, label = re.fullmatch(r"(\S+) \((.*)\)", cell).groups()
        assert_printed(value, p["beta"][m], f"β {m}")
        lo, hi = p["beta_interval"][m]
        assert hi - lo <= 1e-9, f"β {m} is pinned"
        bound = {"upper bound": DEFAULT.beta_max[BETA_MUSCLES.index(m)], "lower bound": 0.0}.get(label)
        if bound is not None:
            assert p["beta"][m] == pytest.approx(bound, abs=1e-9)
        else:
            assert label == "inside" and 0 < p["beta"][m] < DEFAULT.beta_max[BETA_MUSCLES.index(m)]
    paper = next(r for r in table_rows(T2, "### Coefficients of the extensor mechanism") if r[0] == "paper")
    for m, cell in zip(BETA_MUSCLES, paper[1:], strict=True):
        assert printed(cell.split()[0])[0] == PAPER_TABLE2["beta"][m]


def test_table2_cost_bound_gap_and_residuals(t2, t2_slsqp):
    p, q = _posture(t2), _posture(t2_slsqp)
    cost, bound, gap = find(T2, rf"Ours: ({_NUMBER}) \(the paper's cost.*?`lower_bound` is ({_NUMBER}) \(`gap` ({_NUMBER}), closed by the exact dual bound; the gap is what the checks' tolerances allow an accepted point to save")
    assert_printed(cost, p["cost"], "cost")
    assert_printed(bound, p["lower_bound"], "lower bound")
    assert_printed(gap, p["gap"], "gap")
    assert p["certificate"]["closed_by"] == "dual"
    (agree,) = find(T2, r"the same to (10⁻¹³) from both methods")
    assert rel(q["cost"], p["cost"]) <= printed(agree)[0]
    # Rounding: within 64 units in the last place of the load's moments and of the forces.
    moment_ulp = np.spacing(max(abs(m) for m in p["mext_Nm"].values()))
    force_ulp = np.spacing(max(p["force_N"].values()))
    assert p["residuals"]["equilibrium_Nm"] <= 64 * moment_ulp and p["residuals"]["hill_N"] <= 64 * force_ulp
    assert q["residuals"]["equilibrium_Nm"] <= 1e-15 and not q["certified_kkt"]


def test_table2_who_carries_the_load(t2):
    F = _posture(t2)["force_N"]
    (lu,) = find(T2, r"LU nearly so \((\d+) µN\)")
    assert_printed(lu, F["LU"] * 1e6)
    edc, ui, ri = find(T2, rf"Ours: EDC \(({_NUMBER}) N\), UI \(({_NUMBER}) N\), RI \(({_NUMBER}) N\)")
    for s, m in ((edc, "EDC"), (ui, "UI"), (ri, "RI")):
        assert_printed(s, F[m], m)
    r_edc, r_ui = find(T2, rf"EDC ({_NUMBER}) times, UI ({_NUMBER}) times smaller")
    assert_printed(r_edc, PAPER_TABLE2["force_N"]["EDC"] / F["EDC"])
    assert_printed(r_ui, PAPER_TABLE2["force_N"]["UI"] / F["UI"])


def _bands(F, b):
    """Band tensions of docs/model.md §2, written out (b in EDC, LU, RI, UI order)."""
    rb = b["EDC"] * F["EDC"] + b["LU"] * F["LU"] + b["RI"] * F["RI"]
    ub = b["EDC"] * F["EDC"] + b["UI"] * F["UI"]
    te = 0.992 * rb + 0.995 * ub
    es = (1 - b["UI"]) * F["UI"] + (1 - b["LU"]) * F["LU"] + (1 - 2 * b["EDC"]) * F["EDC"]
    return rb, ub, te, es


def _moments(F, b, r):
    """Joint moments (N·m) of docs/model.md §3 from the band tensions."""
    rb, ub, te, es = _bands(F, b)
    dip = F["FDP"] * r["FDP/DIP"] - te * r["TE/DIP"]
    pip = F["FDP"] * r["FDP/PIP"] + F["FDS"] * r["FDS/PIP"] - rb * r["RB/PIP"] - ub * r["UB/PIP"] - es * r["ES/PIP"]
    mcp = (F["FDP"] * r["FDP/MCP"] + F["FDS"] * r["FDS/MCP"] + F["LU"] * r["LU/MCP"] + F["RI"] * r["RI/MCP"]
           + F["UI"] * r["UI/MCP"] - F["EDC"] * r["EDC/MCP"])
    return np.array([dip, pip, mcp])


def test_table2_sign_convention_paragraph(t2):
    p = _posture(t2)
    F, b, r = p["force_N"], {m: (v if v is not None else 0.0) for m, v in p["beta"].items()}, p["moment_arms_m"]
    rb, ub, te, es = _bands(F, b)
    s_rb, s_ub, s_te = find(T2, rf"F_RB = ({_NUMBER}) N and F_UB = ({_NUMBER}) N, so F_TE = 0.992 F_RB \+ 0.995 F_UB = ({_NUMBER}) N")
    assert_printed(s_rb, rb), assert_printed(s_ub, ub), assert_printed(s_te, te)
    (s_dip,) = find(T2, rf"extends the DIP by exactly ({_NUMBER}) N·mm")
    assert_printed(s_dip, te * r["TE/DIP"] * 1e3)
    (s_es,) = find(T2, rf"\(F_ES = ({_NUMBER}) N\)")
    assert_printed(s_es, es)
    s_edc, s_ri, s_ui, s_net = find(T2, rf"EDC extends \(({_NUMBER}) N·mm\) while RI and UI flex \(({_NUMBER}) and ({_NUMBER}) N·mm\): net ({_NUMBER}) N·mm")
    assert_printed(s_edc, -F["EDC"] * r["EDC/MCP"] * 1e3)
    assert_printed(s_ri, F["RI"] * r["RI/MCP"] * 1e3)
    assert_printed(s_ui, F["UI"] * r["UI/MCP"] * 1e3)
    assert_printed(s_net, _moments(F, b, r)[2] * 1e3)
    # The paper's forces and β with our moment arms.
    (triple,) = find(T2, r"make the muscle moments \((.*?)\) N·mm")
    paper = _moments(PAPER_TABLE2["force_N"], PAPER_TABLE2["beta"], r) * 1e3
    for s, v in zip(numbers(triple), paper, strict=True):
        assert_printed(s, v)


def test_table2_opposite_sign(table2):
    flipped = problem_from_arrays("table2_flipped", table2.theta, -table2.mext, table2.params)
    p = _posture(solve(flipped).to_json())
    fdp, ui, edc, cost = find(T2, rf"our model answers FDP ({_NUMBER}) N, UI ({_NUMBER}) N, EDC ({_NUMBER}) N, FDS, LU and RI silent, β_EDC = β_UI = 0, cost ({_NUMBER}) \(certified\)")
    for s, m in ((fdp, "FDP"), (ui, "UI"), (edc, "EDC")):
        assert_printed(s, p["force_N"][m], m)
    assert all(p["force_N"][m] == 0 for m in ("FDS", "LU", "RI"))
    assert p["beta"]["EDC"] == pytest.approx(0, abs=1e-9) and p["beta"]["UI"] == pytest.approx(0, abs=1e-9)
    assert_printed(cost, p["cost"], "cost")
    assert p["certified_kkt"] and p["gap"] <= 1e-6


def test_table2_read_in_newton_metres(table2, t2):
    in_nm = problem_from_arrays("table2_nm", table2.theta, table2.mext * 1e3, table2.params)
    p = _posture(solve(in_nm).to_json())
    assert p["status"] == "infeasible"
    d = p["diagnosis"]
    block = find(T2, r"diagnosis\n\n((?: {4}[^\n]*\n)+)", loose=False)[0]
    assert " ".join(block.split()) == d["message"]
    total, dip, pip, mcp = find(T2, rf"\(total shortfall ({_NUMBER}) N·m; the extending moment ranges the muscles can make are down to ({_NUMBER}), ({_NUMBER}) and ({_NUMBER}) N·m")
    assert_printed(total, d["shortfall_Nm"])
    for s, j in zip((dip, pip, mcp), d["joints"], strict=True):
        assert_printed(s, j["range_Nm"][0], j["joint"])
    need, fmax, cap = find(T2, rf"would need ({_NUMBER}) N of EDC, more than its capacity \(({_NUMBER}) N × ({_NUMBER})\)")
    k = MUSCLES.index("EDC")
    assert_printed(need, 1e3 * _posture(t2)["force_N"]["EDC"])
    assert_printed(fmax, DEFAULT.fmax[k]), assert_printed(cap, max_force_ratio(DEFAULT)[k])
    assert printed(need)[0] > printed(fmax)[0] * printed(cap)[0]


def test_table2_fmax_level(table2, t2):
    scaled = table2.params.with_overrides({"fmax": {m: float(v) * 35 / 45 for m, v in zip(MUSCLES, DEFAULT.fmax, strict=True)}})
    p = _posture(solve(table2.with_params(scaled)).to_json())
    new, old = find(T2, rf"the forces are unchanged to six digits and the cost becomes ({_NUMBER}) = ({_NUMBER}) × \(45/35\)²")
    assert_printed(new, p["cost"]), assert_printed(old, _posture(t2)["cost"])
    for m in MUSCLES:
        assert p["force_N"][m] == pytest.approx(_posture(t2)["force_N"][m], rel=5e-6, abs=1e-15)
    # The paper's F/a against our Fmax.
    a_paper = {r[0]: printed(r[3])[0] for r in table_rows(T2, "### Forces, activations, strains, neural activations")}
    pairs = find(T2, rf"FDS ({_NUMBER}) N, UI ({_NUMBER}) N, EDC ({_NUMBER}) N, LU ({_NUMBER}) N, which approximate")
    ratios = []
    for s, m in zip(pairs, ("FDS", "UI", "EDC", "LU"), strict=True):
        fa = PAPER_TABLE2["force_N"][m] / a_paper[m]
        assert abs(fa - printed(s)[0]) <= max(printed(s)[1], 0.5)  # F/a from 2-3 digit inputs
        ratios.append(fa / DEFAULT.fmax[MUSCLES.index(m)])
    lo, hi = find(T2, rf"are ({_NUMBER})–({_NUMBER}) of ours")
    assert_printed(lo, min(ratios)), assert_printed(hi, max(ratios))
    (u,) = find(T2, r"map the paper's printed activations a to u = \((.*?)\)")
    got = neural_from_activation(np.array([a_paper[m] for m in MUSCLES]), DEFAULT.shape_A)
    for s, v in zip(numbers(u), got, strict=True):
        assert_printed(s, v)


def test_table2_strains(t2):
    p = _posture(t2)
    slope, eps, dl = find(T2, rf"ε ≈ ({_NUMBER}) r \(a slight stretch.*?ε_EDC = ({_NUMBER}), Δl_EDC = ({_NUMBER}) µm")
    b1b2em = 0.03 * 7 * 0.5
    assert_printed(slope, b1b2em * 0.5 / (1 + b1b2em**2))  # docs/model.md §8
    assert_printed(eps, p["strain"]["EDC"]), assert_printed(dl, p["length_change_m"]["EDC"] * 1e6)


def test_table2_multistart(t2, t2_slsqp, table2):
    runs = t2_slsqp["multistart"][0]
    best = _posture(t2)["cost"]
    c_opt, c_high, pct, c_lu = find(T2, rf"the certified optimum \(({_NUMBER})\), a point of cost ({_NUMBER}), ({_NUMBER}) % higher, that SLSQP's own test accepts as converged, and a third at ({_NUMBER})\.")
    counts = find(T2, r"On the machine that wrote this page (\d+) runs reach the optimum, (\d+) the higher point and (\d+) the third")
    assert len(runs) == 20 and sum(map(int, counts)) == len(runs)
    # Every converged run ends at one of the three points, to the digits printed. How the
    # starts split among them is decided near a saddle by the last digits of the
    # arithmetic, which the page says may move a start or two: the counts get that room.
    optima = [printed(c) for c in (c_opt, c_high, c_lu)]
    ended = Counter(next(k for k, (v, half) in enumerate(optima) if abs(r["cost"] - v) <= half)
                    for r in runs if r["converged"] and r["success"])
    assert sum(ended.values()) >= len(runs) - 2
    assert all(ended[k] >= 1 and abs(ended[k] - int(n)) <= 2 for k, n in enumerate(counts)), (ended, counts)
    assert_printed(c_opt, best)
    assert_printed(pct, 100 * (max(r["cost"] for r in runs if r["converged"]) / best - 1))
    distinct, worst = find(T2, rf"\(`multistart_summary`: (\d+) distinct optima, the worst ({_NUMBER}) % above the proven bound\)")
    s = t2_slsqp["multistart_summary"][0]
    assert s["distinct_optima"] == int(distinct)
    assert_printed(worst, 100 * s["worst_gap_to_bound"])
    # The points, as the page's snippet inspects them.
    nlp = posture_nlp(PostureBlock.of(table2).rows(0), table2.params)
    rng = np.random.default_rng(0)
    points = []
    for _ in range(20):
        z, run = nlp.solve(nlp.random_start(rng), ftol=1e-12, maxiter=200)
        if run["converged"]:
            points.append((run["cost"], hill_force(z[6:12], z[:6], table2.params), z[12:]))
    b_ri_max, ui, edc, b_ui = find(T2, rf"RI silent\*\* with β_RI anywhere between 0 and ({_NUMBER}) \(UI ({_NUMBER}) N, EDC ({_NUMBER}) N, β_UI ({_NUMBER})\)")
    high = [pt for pt in points if rel(pt[0], optima[1][0]) < 1e-5]
    assert high and all(abs(F[MUSCLES.index("RI")]) < 1e-9 for _, F, _ in high)  # silent: ~1e-16 N
    assert_printed(b_ri_max, max(z[BETA_MUSCLES.index("RI")] for _, _, z in high))
    assert_printed(ui, high[0][1][MUSCLES.index("UI")]), assert_printed(edc, high[0][1][MUSCLES.index("EDC")])
    assert_printed(b_ui, high[0][2][BETA_MUSCLES.index("UI")])
    (b_lu,) = find(T2, rf"LU all but silent \(under a tenth of its force at the optimum\) with β_LU under ({_NUMBER}):")
    lu = [pt for pt in points if rel(pt[0], optima[2][0]) < 1e-5]
    optimum_lu = _posture(t2)["force_N"]["LU"]
    assert lu and all(F[MUSCLES.index("LU")] < 0.1 * optimum_lu for _, F, _ in lu), (optimum_lu, lu)
    assert all(z[BETA_MUSCLES.index("LU")] < float(b_lu) for _, _, z in lu)


def test_table2_validate_warnings(table2):
    (arms,) = find(T2, r"past the peak of (\w+)\s+bowstring moment-arm laws")
    find(T2, r"so `relaxfinger validate` warns four times \(once per joint, once for the moment arms\)")
    ranges = [w for w in table2.warnings if "outside the usual range" in w]
    peaks = [w for w in table2.warnings if "past the peak" in w]
    assert len(table2.warnings) == 4 and len(ranges) == 3 and len(peaks) == 1
    assert len(re.findall(r"[A-Z]+/[A-Z]+ \((?:DIP|PIP|MCP) > ", peaks[0])) == {"five": 5}[arms]


# --------------------------------------------------------------------------- README.md


def _solve_rows(block: str):
    for ln in block.splitlines():
        cells = ln.split()
        if len(cells) >= 13 and cells[0].isdigit() and cells[1] in ("optimal", "infeasible", "failed"):
            yield int(cells[0]), cells[1], cells[2], cells[3:9], cells[9:13]


def _check_rows(block, doc):
    rows = list(_solve_rows(block))
    assert rows
    for k, status, cost, forces, betas in rows:
        p = doc["postures"][k]
        assert p["status"] == status
        assert_printed(cost, p["cost"], f"cost {k}")
        for m, s in zip(MUSCLES, forces, strict=True):
            assert_printed(s, p["force_N"][m], f"{m} {k}")
        for m, s in zip(BETA_MUSCLES, betas, strict=True):
            assert (p["beta"][m] is None) if s == "-" else (abs(p["beta"][m] - float(s)) <= 5e-4 + 1e-12)


def test_readme_solve_outputs(t2, closing):
    (block,) = find("README.md", r"\$ relaxfinger solve problems/table2.toml\n(.*?)```")
    _check_rows(block, t2)
    (block,) = find("README.md", r"\$ relaxfinger solve problems/closing_opening.toml --json closing_opening.json\n(.*?)```")
    _check_rows(block, closing)
    n, opt = find("README.md", r"closing_opening: (\d+) posture\(s\).*?summary: (\d+) optimal, 0 infeasible, 0 failed")
    assert closing["summary"]["n"] == int(n) and closing["summary"]["optimal"] == int(opt)


def test_readme_certified_trajectory_and_api(t2, closing):
    (n,) = find("README.md", r"All (\d+) postures are certified \(`certified_kkt` and a proven gap below 10⁻⁶ at every\s+posture\)")
    ps = closing["postures"]
    assert len(ps) == int(n) and all(p["certified_kkt"] and p["gap"] <= 1e-6 for p in ps)
    (cost,) = find("README.md", rf"# optimal True ({_NUMBER})")
    assert_printed(cost, _posture(t2)["cost"])
    assert _posture(t2)["status"] == "optimal" and _posture(t2)["certified_kkt"]


def test_readme_gap_on_the_shipped_problems(t2, closing):
    find("README.md", r"within 10⁻⁶ relative on the shipped problems")
    coarse = solve(load_problem(PROBLEMS / "closing_opening_coarse.toml")).to_json()
    for doc in (t2, closing, coarse):
        assert all(p["gap"] is not None and p["gap"] <= 1e-6 for p in doc["postures"])


# --------------------------------------------------------------------------- docs/method.md

M = "docs/method.md"


def test_method_measured_gaps(t2, closing, random200):
    g_co, g_t2, g_rand = find(M, rf"largest gap is ({_NUMBER}) on the closing–opening motion, ({_NUMBER}) on Table 2 and ({_NUMBER}) on 200 random submaximal loads \(seed 1\), every one closed by the dual bound")
    for s, doc in ((g_co, closing), (g_t2, t2), (g_rand, random200)):
        assert_printed(s, max(p["gap"] for p in doc["postures"]))
        assert all(p["certificate"]["closed_by"] == "dual" for p in doc["postures"])
    assert len(random200["postures"]) == 200


def test_method_quadratic_floor():
    lo, hi, limit = find(M, rf"κ_i between ({_NUMBER}) and ({_NUMBER}),.*?1/\(1 \+ \(b1 b2 ε_max\)²\) = ({_NUMBER})")
    kappa = quadratic_floor(DEFAULT)
    assert_printed(lo, kappa.min()), assert_printed(hi, kappa.max())
    assert_printed(limit, 1 / (1 + (0.03 * 7 * 0.5) ** 2))


def test_method_multistart_and_slsqp(t2, t2_slsqp, closing):
    distinct, worst = find(M, rf"--method slsqp --starts 20`: (\d+) distinct optima, the worst ({_NUMBER}) % above the bound")
    s = t2_slsqp["multistart_summary"][0]
    assert s["distinct_optima"] == int(distinct)
    assert_printed(worst, 100 * s["worst_gap_to_bound"])
    (points,) = find(M, r"--method slsqp --starts 20` ends at (\d+) distinct\s+points")
    assert s["distinct_optima"] == int(points)
    (agree,) = find(M, r"agrees with the alternating method's certified answer to (10⁻¹³) relative in cost")
    assert rel(_posture(t2_slsqp)["cost"], _posture(t2)["cost"]) <= printed(agree)[0]
    (within,) = find(M, r"agree in cost to within\s+(10⁻¹¹) relative at every posture")
    assert _largest_cost_difference("slsqp", closing) <= printed(within)[0]


def test_method_lifted_agrees(closing):
    (within,) = find(M, r"it agrees with\s+`alternating` to rounding, (10⁻¹⁴) relative in cost at every posture")
    assert _largest_cost_difference("lifted", closing) <= printed(within)[0]


def _largest_cost_difference(method: str, closing) -> float:
    """The largest relative cost difference of ``method`` from the alternating method's
    answer ``closing`` over the closing–opening postures."""
    other = solve(load_problem(PROBLEMS / "closing_opening.toml"), method, certify=False).to_json()
    c_alt = np.array([p["cost"] for p in closing["postures"]])
    c = np.array([p["cost"] for p in other["postures"]])
    return float(np.max(np.abs(c - c_alt) / c_alt))


def test_method_diagnosis_example(table2):
    in_nm = problem_from_arrays("table2_nm", table2.theta, table2.mext * 1e3, table2.params)
    d = _posture(solve(in_nm).to_json())["diagnosis"]
    (block,) = find(M, r"#2-units-nm-or-nmm\)\):\n\n((?: {4}[^\n]*\n)+)", loose=False)
    assert " ".join(block.split()) == d["message"]


def test_method_beta_intervals(t2, closing):
    find(M, r"On the paper's Table 2 posture all four β are pinned")
    assert all(hi - lo <= 1e-9 for lo, hi in _posture(t2)["beta_interval"].values())
    find(M, r"β_EDC is pinned and the\s+others are free")
    for p in closing["postures"]:
        iv = p["beta_interval"]
        assert iv["EDC"][1] - iv["EDC"][0] <= 1e-9
        assert all(iv[m] == [0.0, 1.0] for m in ("LU", "RI", "UI"))


def test_method_capacities():
    lo, hi, lu = find(M, rf"is ({_NUMBER})\s+to ({_NUMBER}) with the default ia of FDP, FDS, RI, UI and EDC, and ({_NUMBER}) for LU")
    cap = max_force_ratio(DEFAULT)
    others = np.delete(cap, MUSCLES.index("LU"))
    assert_printed(lo, others.min()), assert_printed(hi, others.max()), assert_printed(lu, cap[MUSCLES.index("LU")])
    row = next(r for r in table_rows("docs/model.md", "Defaults per muscle:") if r[0].startswith("capacity"))
    for m, s in zip(MUSCLES, row[1:7], strict=True):
        assert_printed(s, cap[MUSCLES.index(m)], m)


# --------------------------------------------------------------------------- benchmarks/README.md

B = "benchmarks/README.md"


def test_benchmark_ratios_agree_with_their_table():
    rows = {r[0]: (float(r[1]), float(r[2])) for r in table_rows(B, "| method | in-process solve time (s)")}
    ref_fresh = rows["slsqp, single start, warm-started, fresh process"][0]
    ref_built = rows["slsqp, single start, warm-started"][0]
    for name, (t, ratio) in rows.items():
        ref = ref_fresh if "fresh process" in name else ref_built
        exact = ref / t
        err = exact * (0.0005 / t + 0.0005 / ref)  # the times are printed to 1 ms
        assert abs(exact - ratio) <= 0.005 + err, name
    def secs(name):
        return rows[name][0]

    def ratio(name):
        return rows[name][1]

    certified, ipopt = "alternating CLARABEL + lower bounds (already built)", "ipopt, single start, warm-started"
    for pattern, values in (
            (rf"\(this table: ({_NUMBER})× CLARABEL, ({_NUMBER})× OSQP\)",
             (ratio("alternating CLARABEL, stacked (already built)"), ratio("alternating OSQP, stacked (already built)"))),
            (rf"this table\s+({_NUMBER})× CLARABEL and ({_NUMBER})× OSQP\)",
             (ratio("alternating CLARABEL, stacked, fresh process"), ratio("alternating OSQP, stacked, fresh process"))),
            (rf"takes ({_NUMBER}) s in process and ({_NUMBER}) s in a fresh process",
             (secs(certified), secs("alternating CLARABEL + lower bounds, fresh process"))),
            (rf"rows: ({_NUMBER})× and ({_NUMBER})× faster than warm-started SLSQP",
             (ratio(certified), ratio("alternating CLARABEL + lower bounds, fresh process"))),
            (rf"is ({_NUMBER})× faster than IPOPT warm-started per posture \(({_NUMBER}) s\)",
             (secs(ipopt) / secs(certified), secs(ipopt)))):
        for printed_value, value in zip(find(B, pattern), values, strict=True):
            assert_printed(printed_value, value)


def test_benchmark_certificate_table(t2, closing, random200):
    # (The near-capacity rows: tests/test_certificate_gaps_doc.py.)
    rows = [r for r in table_rows(B, "| set | postures | optimal | largest gap") if not r[0].startswith("near capacity")]
    docs = {"closing_opening": closing, "table2": t2, "random, 2–40 % Fmax (seed 1)": random200}
    assert [r[0] for r in rows] == list(docs)
    for r in rows:
        ps = docs[r[0]]["postures"]
        gaps = [p["gap"] for p in ps]
        stages = Counter(p["certificate"]["closed_by"] for p in ps)
        improved = sum(bool(p["certificate"].get("improved")) for p in ps)
        assert int(r[1]) == len(ps) and int(r[2]) == sum(p["status"] == "optimal" for p in ps)
        assert_printed(r[3], max(gaps), r[0])
        assert int(r[4]) == sum(g > 1e-6 for g in gaps)
        assert r[5] == ", ".join(f"{k}: {v}" for k, v in stages.items())
        assert int(r[6]) == improved
    (gap,) = find(B, rf"\(the largest here is ({_NUMBER})\)")
    assert_printed(gap, max(p["gap"] for p in closing["postures"]))


# --------------------------------------------------------------------------- docs/compare.md


@pytest.fixture(scope="module")
def compare_data():
    """The committed output of relaxfinger compare problems/bench/*.toml --out reports/compare."""
    folder = ROOT / "reports" / "compare"
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))["summary"]
    with open(folder / "runs.csv", encoding="utf-8") as fh:
        runs = list(csv.DictReader(fh))
    return summary, runs


def _runs(runs, method, tolerance, start):
    return [r for r in runs if r["method"] == method and r["tolerance"] == tolerance and r["start"] == start]


def test_compare_postures():
    total, co, rand, near, degen = find("docs/compare.md", r"(\d+) postures: the closing–opening trajectory \((\d+)\), (\d+)\s+random postures with submaximal loads, (\d+) near capacity.*?(\d+) degenerate ones")
    n = {p.stem: load_problem(p).n for p in sorted((PROBLEMS / "bench").glob("*.toml"))}
    assert n == {"closing_opening": int(co), "random_submaximal": int(rand), "near_capacity": int(near),
                 "degenerate": int(degen), "table2": 1}
    assert sum(n.values()) == int(total)


def test_compare_table(compare_data):
    summary, _ = compare_data
    labels = {
        "lifted": ["lifted"],
        "alternating SCS / OSQP / CLARABEL, warm": [f"alternating {s} warm" for s in ("SCS", "OSQP", "CLARABEL")],
        "alternating, cold (any QP solver)": [f"alternating {s} cold" for s in ("SCS", "OSQP", "CLARABEL")],
        "slsqp, tol 1e-12, warm": ["slsqp tol 1e-12 warm"], "slsqp, tol 1e-8, warm": ["slsqp tol 1e-08 warm"],
        "ipopt, tol 1e-12, warm": ["ipopt tol 1e-12 warm"], "ipopt, tol 1e-8, warm": ["ipopt tol 1e-08 warm"],
    }
    rows = table_rows("docs/compare.md", "| configuration | success | at optimum")
    assert [r[0] for r in rows] == list(labels)
    for r in rows:
        for label in labels[r[0]]:
            s = summary[label]
            assert_printed(r[1].rstrip(" %"), 100 * s["success_rate"], label)
            assert_printed(r[2].rstrip(" %"), 100 * s["at_optimum_rate"], label)
            if r[3].startswith("<"):
                assert s["max_gap"] < printed(r[3].lstrip("< "))[0], label
            else:
                assert_printed(r[3], s["max_gap"], label)


def test_compare_slsqp_and_ipopt_findings(compare_data):
    _, runs = compare_data
    lo, hi, warm_n, total, warm_gap, cold_n, cold_gap = find(
        "docs/compare.md", r"lands in a worse local optimum\s+on (\d+)–(\d+) % of the postures at `ftol` 1e-12: warm-started on (\d+) of (\d+) \(up to (\d+) % above\s+the optimum\), from cold starts on (\d+) \(up to (\d+) %\)")

    def local(rs):
        worse = [r for r in rs if r["success"] == "1" and r["at_optimum"] == "0"]
        return len(worse), max(float(r["gap"]) for r in worse)

    for n_s, gap_s, start in ((warm_n, warm_gap, "warm"), (cold_n, cold_gap, "cold")):
        rs = _runs(runs, "slsqp", "1e-12", start)
        assert len(rs) == int(total)
        n, gap = local(rs)
        assert n == int(n_s) and abs(100 * gap - int(gap_s)) <= 0.5
    shares = [100 * int(n) / int(total) for n in (warm_n, cold_n)]
    assert round(min(shares)) == int(lo) and round(max(shares)) == int(hi)
    lo, hi = find("docs/compare.md", r"at `ftol` 1e-8 it also fails\s+relaxfinger's equilibrium check on (\d+)–(\d+) %")
    fail = [100 * sum(r["success"] == "0" for r in _runs(runs, "slsqp", "1e-08", s)) / int(total) for s in ("warm", "cold")]
    assert round(min(fail)) == int(lo) and round(max(fail)) == int(hi)
    ip_warm, ip_cold = find("docs/compare.md", r"still ends in a local optimum\s+on (\d+) postures warm-started and (\d+) from cold starts")
    for n_s, start in ((ip_warm, "warm"), (ip_cold, "cold")):
        assert local(_runs(runs, "ipopt", "1e-12", start))[0] == int(n_s)
    at_warm, at_cold = find("docs/compare.md", rf"finds the optimum more often \(({_NUMBER}) % warm-started, ({_NUMBER}) %\s+from cold starts at `tol` 1e-12\)")
    for pct, start in ((at_warm, "warm"), (at_cold, "cold")):
        rs = _runs(runs, "ipopt", "1e-12", start)
        assert_printed(pct, 100 * sum(r["at_optimum"] == "1" for r in rs) / len(rs))
    (pct,) = find("docs/compare.md", r"at 1e-8 its residuals\s+fail the checks on about (\d+) %")
    fail = 100 * sum(r["success"] == "0" for r in _runs(runs, "ipopt", "1e-08", "warm")) / int(total)
    assert round(fail) == int(pct)
    # The benchmarks page quotes the same counts.
    warm_b, gap_b, cold_b, cold_gap_b = find(B, r"ends above the\s+certified optimum at (\d+) of 373 postures warm-started \(by up to (\d+) %\) and (\d+) from cold\s+starts \(by up to (\d+) %\)")
    assert (warm_b, gap_b, cold_b, cold_gap_b) == (warm_n, warm_gap, cold_n, cold_gap)


def test_number_parser():
    assert printed("2.79455 × 10⁻⁶") == pytest.approx((2.79455e-6, 5e-12))
    assert printed("−0.808") == pytest.approx((-0.808, 5e-4))
    assert printed("9.1e-11") == pytest.approx((9.1e-11, 5e-13))
    assert printed("3.9e-7")[0] == pytest.approx(3.9e-7)
    with pytest.raises(AssertionError):
        assert_printed("0.0878", 0.08786)
    with pytest.raises(AssertionError):
        assert_printed("0", 1e-9)
    assert math.isclose(printed("10⁻¹³")[0], 1e-13)


# --------------------------------------------------------------------------- docs/sweep.md


def test_sweep_significance_and_committed_correlations():
    """The committed output of the Table 2 sweep (reports/sweep_table2, its manifest names
    the command) against the correlations docs/sweep.md quotes."""
    s1000, s100 = find("docs/sweep.md", rf"differs from 0 at the 5 % level\s+\(({_NUMBER}) for 1000 samples, ({_NUMBER}) for 100\)")
    assert_printed(s1000, 1.96 / math.sqrt(999)), assert_printed(s100, 1.96 / math.sqrt(99))
    folder = ROOT / "reports" / "sweep_table2"
    with open(folder / "sensitivity.csv", encoding="utf-8") as fh:
        rho = {(r["parameter"], r["output"]): r["rho_mean_over_postures"] for r in csv.DictReader(fh)}
    te, fmax_edc, lu = find("docs/sweep.md", rf"DIP moment arm \(ρ = ({_NUMBER}):.*?EDC's F_max \(ρ = ({_NUMBER}) for both:.*?its own MCP moment arm \(ρ = ({_NUMBER})\)")
    assert_printed(te, float(rho["moment_arms.TE/DIP", "force_N.EDC"]))
    assert_printed(fmax_edc, float(rho["fmax.EDC", "activation.EDC"]))
    assert_printed(fmax_edc, float(rho["fmax.EDC", "cost"]))
    assert_printed(lu, float(rho["moment_arms.LU/MCP", "force_N.LU"]))
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert summary["samples"] == 1000
    n_par, n_out = find("docs/sweep.md", r"with (\d+) parameters and (\d+) outputs, a few pairs pass")
    assert len(summary["parameters"]) == int(n_par) and len(summary["outputs"]) == int(n_out)


def test_readme_exit_status_examples(capsys, tmp_path, table2):
    from cli_cases import run

    name, status, msg = find("README.md", r"`relaxfinger (sweep)` with `--vary pcsa=20%` exits with status (\d) \(`(unknown parameter 'pcsa')`\)")
    code, _, err = run(capsys, name, PROBLEMS / "table2.toml", "--samples", 2, "--vary", "pcsa=20%",
                       "--out", tmp_path / "sweep", "--workers", 0)
    assert code == int(status) and msg in err and err.startswith("relaxfinger: error: ")
    (status,) = find("README.md", r"the paper's Table 2 moments read in N·m cannot be held by the muscles at all\s+\(exit status (\d), posture `infeasible`")
    nm = tmp_path / "table2_nm.toml"
    nm.write_text((PROBLEMS / "table2.toml").read_text(encoding="utf-8").replace('units = "N*mm"', 'units = "N*m"'),
                  encoding="utf-8")
    code, _, _ = run(capsys, "solve", nm, "--json", tmp_path / "r.json", "--quiet")
    doc = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert code == int(status) and doc["postures"][0]["status"] == "infeasible"
