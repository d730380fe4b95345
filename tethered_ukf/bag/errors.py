"""The exceptions of :mod:`tethered_ukf.bag`."""

__all__ = ['BagError', 'RecordError']


class BagError(ValueError):
    """A bag that cannot be read as asked, with the reason."""


class RecordError(BagError):
    """
    One message whose fields cannot make the record or sample asked for.

    The reader counts these as skipped messages, the estimator as rejected samples; never
    a reason to stop reading.

    Parameters
    ----------
    message
        What is wrong, for a person.
    reason
        A short label to count it under (``inconsistent joint state``, ...).

    """

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason
