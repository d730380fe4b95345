"""``python -m tethered_ukf``: the ``tethered-ukf`` command line."""

import sys

from tethered_ukf.cli import main

sys.exit(main())
