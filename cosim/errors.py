"""The project's one error hierarchy and its exit codes (``docs/errors.md``).

* :class:`UserError` — the input is wrong (a file, a row, a column, a variable, a path).  The
  message is one line that names the culprit; the command line prints it and exits 2.
* A case that stops on a simulation error is not an exception at this level: its partial
  results are kept and the command line exits 1.
* Anything else is a bug: the command line shows the traceback and exits 3.
"""

from __future__ import annotations

#: exit codes of the ``shipcosim`` command line
EXIT_OK, EXIT_CASE_ERROR, EXIT_USER_ERROR, EXIT_BUG = 0, 1, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class ShipCosimError(Exception):
    """Base of every error the project raises on purpose."""


class UserError(ShipCosimError, ValueError):
    """Bad input: the message is one line naming the file, row, column, variable or path."""


class FMULoadError(UserError):
    """An FMU file cannot be used (not a zip, no or bad modelDescription.xml, an FMI version
    or interface this master does not run, no binary for this platform)."""


class BudgetError(UserError):
    """A run would need more memory, disk or sub-steps than allowed; names the estimate."""


class OutputError(UserError):
    """A write would leave ``--out``, replace a file the run did not create, or displace an
    input."""
