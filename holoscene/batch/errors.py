"""The exceptions of :mod:`holoscene.batch`.

They end a whole run (a bad *input* never does: it becomes a failed line of ``summary.jsonl``).
All derive from :class:`holoscene.errors.HolosceneError`, so the command line prints them as one
``error: ...`` line and exits with status 2.
"""

from __future__ import annotations

from holoscene.errors import HolosceneError


class BatchError(HolosceneError):
    """The run as a whole cannot go on: no inputs, duplicate ids, every worker lost, ..."""


class RayUnavailableError(BatchError):
    """Ray is not installed, or the cluster named by ``--ray-address`` cannot be joined."""


class BatchInterrupted(BatchError):
    """The run was stopped (Ctrl-C); what finished is kept and a rerun resumes."""
