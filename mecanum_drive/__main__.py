"""``python -m mecanum_drive``: the same entry point as the ``mecanum-drive`` console script."""

from __future__ import annotations

import sys

from mecanum_drive.cli.shell import main

sys.exit(main())
