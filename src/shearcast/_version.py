# SPDX-License-Identifier: BSD-3-Clause
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("shearcast")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"
