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

pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium installed (Debian package 'chromium')")


def chromium(*args, timeout=120):
    cmd = [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
           "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("problem, name", [("closing_opening", "closing_opening"), ("table2", "table2")])
def test_report_opens_in_chromium(tmp_path, problem, name):
    out = tmp_path / name
    assert main(["report", str(ROOT / "problems" / f"{problem}.toml"), "--out", str(out), "--quiet"]) == 0
    url = (out / "index.html").resolve().as_uri()
    run = chromium("--virtual-time-budget=5000", "--dump-dom", url)
    assert run.returncode == 0, run.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", run.stdout)
    assert body, run.stdout[:500]
    attrs = dict(re.findall(r'data-([a-z]+)="(\d+)"', body.group(1)))
    assert int(attrs["images"]) >= 3
    assert attrs["broken"] == "0" and attrs["errors"] == "0"
    console = [ln for ln in run.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    assert not console, console
    ARTEFACTS.mkdir(exist_ok=True)
    shot = ARTEFACTS / f"report_{name}.png"
    run = chromium(f"--screenshot={shot}", "--window-size=1200,2400", "--hide-scrollbars", url)
    assert run.returncode == 0 and shot.exists() and shot.stat().st_size > 10_000
