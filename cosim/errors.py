"""The project's one error hierarchy and its exit codes (``docs/errors.md``).

Every error the project raises on purpose is a :class:`ShipCosimError`, in one of three
branches:

* :class:`UserError` (also a ``ValueError``) — the input is wrong (a file, a row, a column, a
  variable, a path, a parameter).  The message is one line that names the culprit; the command
  line prints it and exits 2.
* :class:`RunError` (also a ``RuntimeError``) — something failed while a run ran (an FMI call,
  a slave inside its step, a QP the solver could not answer, a barrier that is undefined where
  the VS went).  The execution wraps it in ``SimulationError`` with everything recorded up to
  it; the case keeps its partial results and the command line exits 1.
* :class:`UsageError` (also a ``RuntimeError``) — the Python API was called out of order (a
  slave's method out of its lifecycle): a bug in the calling code.

Anything else is a bug: the command line shows the traceback and exits 3.
"""

from __future__ import annotations

#: exit codes of the ``shipcosim`` command line
EXIT_OK, EXIT_CASE_ERROR, EXIT_USER_ERROR, EXIT_BUG = 0, 1, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143
#: the reader of the output went away (a closed pipe): 128 + SIGPIPE, as a shell says it
EXIT_SIGPIPE = 141


class ShipCosimError(Exception):
    """Base of every error the project raises on purpose."""


class UserError(ShipCosimError, ValueError):
    """Bad input: the message is one line naming the file, row, column, variable or path."""


class UnknownNameError(UserError, KeyError):
    """A slave, variable, signal or typed field that does not exist was asked for by name
    (also a ``KeyError``); the message names it and, where short, what there is."""

    def __str__(self) -> str:  # the message as written, not quoted as a KeyError's key
        return str(self.args[0]) if self.args else ""


class RunError(ShipCosimError, RuntimeError):
    """A run failed while it ran; the message names the slave or FMU, the call and the time
    where it can."""


class UsageError(ShipCosimError, RuntimeError):
    """The Python API was used out of order (a bug in the calling code, not bad input)."""


class FMULoadError(UserError):
    """An FMU file cannot be used (not a zip, no or bad modelDescription.xml, an FMI version
    or interface this master does not run, no binary for this platform)."""


class BudgetError(UserError):
    """A run would need more memory, disk or sub-steps than allowed; names the estimate."""


class OutputError(UserError):
    """A write would leave ``--out``, replace a file the run did not create, or displace an
    input."""
