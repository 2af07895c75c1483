"""Test configuration: on CI (CI=true) the property-based tests draw the same examples
every run, so a landing never depends on the luck of the draw; locally they explore
new examples each run (and hypothesis keeps the failures it finds)."""

import os
import sys

from hypothesis import settings

# Shared test modules (e.g. direct_nlp_cases) import by name under any import mode.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
    settings.load_profile("ci")
