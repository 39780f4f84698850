"""The errors a user meets: each is one line naming the problem, and the command line
(``cli.main``) prints it as ``neolane: error: ...`` and exits with code 2.

- ``ParamError`` (``neolane.settings``): a setting or argument that is not allowed.
- ``StoreError``: a result store that cannot be used (damaged, unreadable, held by another
  process); ``runs.store.NotAStore`` (also a ParamError): a file given as a store that
  is not a neolane store.
- ``OutputError``: an output that cannot be written (trajectories, plots, exports, the
  resolved configuration, standard output).
- ``ClusterError``: a Ray cluster that cannot be reached.
"""

from __future__ import annotations

EXIT_USAGE = 2
"""Exit code of every NeolaneError (and of argparse's usage errors)."""
EXIT_INTERRUPTED = 130
"""Exit code of a command interrupted by Ctrl-C (128 + SIGINT)."""


class NeolaneError(Exception):
    """Base of every error the command line reports as one line with exit code 2."""


class StoreError(NeolaneError):
    """A result store that cannot be opened, read or written."""


class OutputError(NeolaneError):
    """An output file (or standard output) that cannot be written."""


class ClusterError(NeolaneError):
    """A Ray cluster that cannot be reached or used."""


def one_line(text: object) -> str:
    """The first non-empty line of a message (library errors can span several)."""
    for line in str(text).splitlines():
        if line.strip():
            return line.strip()
    return str(text).strip()
