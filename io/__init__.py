# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.io: loaders for DICOM series and other volume formats."""
