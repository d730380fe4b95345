"""The ``tethered-ukf`` sub-commands that are not owned by a lower layer."""
