"""The CLI's own error: bad arguments (exit code 2, one line, no traceback)."""


class UsageError(ValueError):
    pass
