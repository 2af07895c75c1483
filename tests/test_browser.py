"""The report in a real browser: headless Chromium opens reports' index.html, every image
loads, no script error and no console message; a screenshot is kept as a test artefact
(test-artifacts/). Skipped where no Chromium is installed (.ci/run installs Debian's
`chromium` package when it is missing)."""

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


def check_page(page: Path, name: str, images: int) -> None:
    """``page`` loads in Chromium with at least ``images`` images, none broken, no script
    error, no console message; its screenshot goes to test-artifacts/NAME.png."""
    url = page.resolve().as_uri()
    run = chromium("--virtual-time-budget=5000", "--dump-dom", url)
    assert run.returncode == 0, run.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", run.stdout)
    assert body, run.stdout[:500]
    attrs = dict(re.findall(r'data-([a-z]+)="(\d+)"', body.group(1)))
    assert int(attrs["images"]) >= images
    assert attrs["broken"] == "0" and attrs["errors"] == "0"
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
    check_page(out / "index.html", f"report_{name}", 3)


def test_sweep_report_opens_in_chromium(tmp_path):
    out = tmp_path / "sweep"
    assert main(["sweep", str(ROOT / "problems" / "table2.toml"), "--samples", "8", "--workers", "0", "--quiet",
                 "--out", str(out)]) == 0
    check_page(out / "index.html", "sweep_table2", 2)
