"""What a Dask worker of a sweep keeps between its samples: the built QP stacks, in a
:class:`~relaxfinger.methods.workspace.Workspace` held by a worker plugin.

Building and canonicalising the alternation's stacks costs more than solving one
sample's postures, so a worker solves every sample it is given in the same workspace
(an answer does not depend on the workspace it was solved in). The plugin makes the
workspace when it is set up on a worker, also on a worker that replaces one that died,
and drops it at teardown. This module imports ``distributed``: it is imported only by a
sweep that runs on Dask.
"""

from __future__ import annotations

import threading

from distributed import WorkerPlugin, get_worker

from ..methods.workspace import Workspace

#: The name the plugin is registered under on every worker of the sweep's cluster.
PLUGIN_NAME = "relaxfinger-sweep-workspace"


class SweepWorkspace(WorkerPlugin):
    """The workspace of one worker's samples (one per thread of the worker: a built stack
    is solved by one thread at a time)."""

    name = PLUGIN_NAME
    idempotent = True  # registered again by a later sweep on the same cluster: the worker keeps its workspace

    def setup(self, worker) -> None:
        """Make the worker's (still empty) workspaces."""
        self._local = threading.local()

    def teardown(self, worker) -> None:
        """Drop what the worker built."""
        self._local = threading.local()

    @property
    def workspace(self) -> Workspace:
        """The workspace of the calling thread, made on first use."""
        ws = getattr(self._local, "workspace", None)
        if ws is None:
            ws = self._local.workspace = Workspace()
        return ws


def register(client) -> None:
    """Set :class:`SweepWorkspace` up on every worker of ``client``'s cluster, present and future."""
    client.register_plugin(SweepWorkspace(), name=PLUGIN_NAME)


def solve_sample_on_worker(problem, vary: dict[str, float], seed: int, index: int) -> dict:
    """:func:`~relaxfinger.studies.sweep.solve_sample` in the workspace of the worker
    (a fresh one where the plugin is not set up)."""
    from .sweep import solve_sample

    plugin = get_worker().plugins.get(PLUGIN_NAME)
    workspace = plugin.workspace if isinstance(plugin, SweepWorkspace) else Workspace()
    return solve_sample(problem, vary, seed, index, workspace)
