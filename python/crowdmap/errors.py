"""Errors that crowdmap raises for bad input, and for a simulation that cannot go on.

`InputError` is what a user can fix: a malformed file, an out-of-range parameter, an array
of the wrong shape. It subclasses `ValueError`, so ``except ValueError`` keeps working; the
command line prints it as one line and exits non-zero without a traceback.

`SimulationError` is a simulated world that left the finite numbers (a robot behaviour
that returned a NaN velocity): the navigation experiment ends the run on it with the
reason ``"controller failed"``.
"""

from __future__ import annotations

from os import PathLike


class InputError(ValueError):
    """Bad input that the user can fix; the message names the file, line or argument."""


class SimulationError(RuntimeError):
    """The simulation cannot go on: its physics produced a state that is not finite."""


def file_error(path: str | PathLike[str], line: int | None, message: str) -> InputError:
    """Build an `InputError` whose message starts with ``path:line:``.

    Parameters
    ----------
    path
        The file the bad input came from.
    line
        1-based line number, or None when the problem concerns the whole file.
    message
        What was wrong and what was expected.
    """
    where = f"{path}:{line}" if line is not None else f"{path}"
    return InputError(f"{where}: {message}")
