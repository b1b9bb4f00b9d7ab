# SPDX-License-Identifier: BSD-3-Clause
"""``python -m shearcast``: the same command line as the ``shearcast`` script."""

import sys

from shearcast.cli import main

sys.exit(main())
