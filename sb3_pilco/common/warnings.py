"""Warning and error classes of ``sb3_pilco``.

Numerical trouble is never silent: it either raises :class:`PILCONumericalError` or
warns with :class:`PILCONumericalWarning`, saying what happened and what was done.
"""


class PILCOWarning(UserWarning):
    """Base class of every warning raised by ``sb3_pilco``."""


class PILCONumericalWarning(PILCOWarning):
    """A numerical repair was applied (added jitter, curbed SNR, covariance repaired to PSD)."""


class PILCOInputWarning(PILCOWarning):
    """Input that is legal but doubtful (e.g. a widely varying start state); the message says the effect."""


class PILCONumericalError(RuntimeError):
    """A computation failed even after the documented repairs (e.g. Cholesky after all retries)."""
