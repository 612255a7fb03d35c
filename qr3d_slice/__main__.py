"""``python -m qr3d_slice`` is the ``qr3d`` command."""

import sys

from .cli import main

sys.exit(main())
