"""Shared by the command-line tests: run ``relaxfinger`` in process and check that it
printed no traceback."""

from __future__ import annotations

from relaxfinger.cli import main


def run(capsys, *argv):
    """``main(argv)`` (arguments as strings); returns (exit status, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    assert "Traceback" not in out, out
    assert "internal error" not in err, err
    return code, out, err
