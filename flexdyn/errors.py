"""Errors the user sees: bad input (exit 2) and numerical failure (exit 3)."""


class FlexdynError(Exception):
    """Base class of errors reported to the user as one line, without a traceback."""

    exit_status = 1


class InputError(FlexdynError):
    """Bad input: names the file, the key and the reason; exit status 2.

    Parameters
    ----------
    where
        ``"FILE: KEY"`` or ``"FILE"``, the place of the error.
    reason
        Why it is wrong, in one short sentence.
    """

    exit_status = 2

    def __init__(self, where: str, reason: str):
        self.where = where
        self.reason = reason
        super().__init__(f"{where}: {reason}" if where else reason)


class NumericalError(FlexdynError):
    """Numerical failure: names the panel, the time and the cause; exit status 3."""

    exit_status = 3

    def __init__(self, panel: str, time: float | None, cause: str):
        self.panel = panel
        self.time = time
        self.cause = cause
        at = f" at t = {time:.6g} s" if time is not None else ""
        super().__init__(f"panel {panel}{at}: {cause}")
