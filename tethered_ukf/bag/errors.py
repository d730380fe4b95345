"""The one exception of :mod:`tethered_ukf.bag`."""

__all__ = ['BagError']


class BagError(ValueError):
    """A bag that cannot be read as asked, with the reason."""
