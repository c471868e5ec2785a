"""The exceptions of gaitflow: one per category of the CLI's exit codes (engine/errors.hpp).

Every exception carries ``exit_code``, the code the CLI exits with for the same error:

- :class:`UsageError` (2): a bad parameter or argument, rejected before any work; also a
  :class:`ValueError`, so code that validates with ``except ValueError`` catches it.
- :class:`InputError` (2): a malformed input file; ``file`` and ``where`` (e.g. ``"line 12"``)
  say where. A subclass of :class:`DataError`.
- :class:`DataError` (3): well-formed input that cannot be used (too few cycles, missing trial).
- :class:`StoreError` (4): the HDF5 store could not be read or written.

Ctrl-C (or a progress callback raising :class:`KeyboardInterrupt`) during a long call raises
:class:`KeyboardInterrupt` after the engine has stopped; nothing is written to the store.
"""


class Error(Exception):
    """Base class of gaitflow's errors (the CLI's exit code in ``exit_code``)."""

    exit_code = 1
    category = "error"


class UsageError(Error, ValueError):
    """A bad parameter or argument (CLI exit code 2)."""

    exit_code = 2
    category = "usage"


class DataError(Error):
    """Input that cannot be used (CLI exit code 3)."""

    exit_code = 3
    category = "data"


class InputError(DataError):
    """A malformed input file (CLI exit code 2): ``file`` and ``where`` name the place."""

    exit_code = 2
    category = "input"
    file = ""
    where = ""


class StoreError(Error):
    """The HDF5 store could not be read or written (CLI exit code 4)."""

    exit_code = 4
    category = "store"
