"""Why a generation stops: the errors ``xformer generate`` turns into its exit codes."""


class GenerateError(RuntimeError):
    """A run cannot go on; the message says why (exit code 1)."""


class InputFilesError(GenerateError):
    """Input files or maps are unusable (``--strict`` with skipped files, a bad skeleton map): exit code 2."""
