"""The report in a real browser: headless Chromium opens reports' index.html, every image
loads, no script error and no console message, and each figure of a report is shown with
its caption under it; a screenshot is kept as a test artefact (test-artifacts/). Skipped
where no Chromium is installed (.ci/run installs Debian's `chromium` package when it is
missing)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from relaxfinger.cli import main

ROOT = Path(__file__).resolve().parents[1]
ARTEFACTS = ROOT / "test-artifacts"
BROWSER = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")

pytestmark = [pytest.mark.skipif(BROWSER is None, reason="no Chromium installed (Debian package 'chromium')"),
              pytest.mark.slow]


def chromium(*args, timeout=120):
    cmd = [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
           "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


# Marks on <body>, after loading, how many images were decoded and laid out at a readable
# size (data-shown) and how many have right under them a visible caption "Figure N. …" with
# links to the figure's SVG and PDF (data-captioned).
_FIGURE_CHECK = (
    "<script>window.addEventListener('load',function(){var im=[].slice.call(document.images);"
    "var shown=im.filter(function(i){var r=i.getBoundingClientRect();"
    "return i.complete&&i.naturalWidth>0&&r.width>300&&r.height>100;});"
    "var captioned=im.filter(function(i){var c=i.nextElementSibling;if(!c||c.tagName!=='P')return false;"
    "var e=c.querySelector('em'),r=c.getBoundingClientRect(),st=getComputedStyle(c);"
    "var links=[].map.call(c.querySelectorAll('a'),function(a){return a.getAttribute('href');});"
    "var ok=links.length===2&&/\\.svg$/.test(links[0])&&/\\.pdf$/.test(links[1]);"
    "return ok&&e&&/^Figure \\d+\\. /.test(e.textContent)&&r.height>20&&r.width>300&&"
    "st.visibility==='visible'&&st.display!=='none'&&r.top>=i.getBoundingClientRect().bottom;});"
    "document.body.dataset.shown=shown.length;document.body.dataset.captioned=captioned.length;});</script>")


def check_page(page: Path, name: str, images: int, figures: int | None = None) -> None:
    """``page`` loads in Chromium with at least ``images`` images, none broken, no script
    error, no console message; with ``figures``, that many figures are shown, each with its
    caption under it; its screenshot goes to test-artifacts/NAME.png."""
    url = page.resolve().as_uri()
    checked = page
    if figures is not None:  # a copy of the page with the figure check, beside it (the figures' links are relative)
        checked = page.with_name("checked_" + page.name)
        checked.write_text(page.read_text(encoding="utf-8").replace("</body>", _FIGURE_CHECK + "</body>"),
                           encoding="utf-8")
    run = chromium("--virtual-time-budget=5000", "--dump-dom", checked.resolve().as_uri())
    assert run.returncode == 0, run.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", run.stdout)
    assert body, run.stdout[:500]
    attrs = dict(re.findall(r'data-([a-z]+)="(\d+)"', body.group(1)))
    assert int(attrs["images"]) >= images
    assert attrs["broken"] == "0" and attrs["errors"] == "0"
    if figures is not None:
        assert int(attrs["images"]) == int(attrs["shown"]) == int(attrs["captioned"]) == figures, attrs
    console = [ln for ln in run.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    assert not console, console
    ARTEFACTS.mkdir(exist_ok=True)
    shot = ARTEFACTS / f"{name}.png"
    run = chromium(f"--screenshot={shot}", "--window-size=1200,2400", "--hide-scrollbars", url)
    assert run.returncode == 0 and shot.exists() and shot.stat().st_size > 10_000


@pytest.mark.parametrize("problem, name", [("closing_opening", "closing_opening"), ("table2", "table2")])
def test_report_opens_in_chromium(tmp_path, problem, name):
    out = tmp_path / name
    assert main(["report", str(ROOT / "problems" / f"{problem}.toml"), "--out", str(out), "--quiet"]) == 0
    check_page(out / "index.html", f"report_{name}", 3, figures=3)


def test_sweep_report_opens_in_chromium(tmp_path):
    out = tmp_path / "sweep"
    assert main(["sweep", str(ROOT / "problems" / "table2.toml"), "--samples", "8", "--workers", "0", "--quiet",
                 "--out", str(out)]) == 0
    check_page(out / "index.html", "sweep_table2", 2)
