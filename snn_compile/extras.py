"""Which extra of ``pip install snn-compile[...]`` brings a missing module, and the version to report.

The core install (the IR, YAML, the reference simulator, the command lines) needs numpy, networkx,
PyYAML, tqdm and matplotlib; each backend or feature is an extra of pyproject.toml. A command that
reaches a module of a missing extra answers with one line naming the extra, never a traceback
(``tests/test_packaging.py`` checks this table against pyproject.toml).
"""

from __future__ import annotations

import argparse

from snn_graph.errors import EXTRA_OF_MODULE, not_installed  # noqa: F401 - the table, re-exported

def missing_extra(error: ModuleNotFoundError) -> str | None:
    """One line for a module of an extra that is not installed, or None for any other missing module."""
    top = (error.name or "").split(".")[0]
    return f"{top} {not_installed(top)}" if top in EXTRA_OF_MODULE else None


def version_line() -> str:
    """What ``--version`` prints: ``snn_graph.cache.provenance()``, which reports carry too."""
    from snn_graph.cache import provenance

    return provenance()


class VersionAction(argparse.Action):
    """``--version``: prints :func:`version_line` (the fingerprint is computed only when asked) and exits."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_line())
        parser.exit()


def run_command(prog: str, command, *args) -> int:
    """``command(*args)`` as a command line runs it: a GraphError or a module of a missing extra becomes
    ``PROG: error: ...`` on stderr and exit code 2; anything else propagates."""
    import sys

    from snn_graph.errors import GraphError

    try:
        return command(*args)
    except GraphError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as e:
        line = missing_extra(e)
        if line is None:
            raise
        print(f"{prog}: error: {line}", file=sys.stderr)
        return 2
