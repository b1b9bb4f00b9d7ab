# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.viewer: the PySide6 desktop viewer (the only subpackage that imports Qt)."""
