"""The one exception type for bad user input.

Plain functions raise `BadInput`; the CLI turns it into a one-line message on stderr and
exit code 2 (Typer/Click's code for usage errors). Raise it *before* writing anything.
"""


class BadInput(ValueError):
    """A value given by the user (option, params.yaml key, file) is not allowed."""
