# SPDX-License-Identifier: BSD-3-Clause
"""One JSON-document mechanism for the objects users save and share (transfer functions,
render recipes): text and file round trips, atomic writes and errors that name the file."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from shearcast._atomic import write_text_atomic
from shearcast.errors import ParameterError

__all__ = ["JsonDocument"]

_D = TypeVar("_D", bound="JsonDocument")


class JsonDocument:
    """Mixin for a class with ``to_dict()`` and ``from_dict(doc)``; ``DOCUMENT`` names it in
    error messages (e.g. ``"recipe"``)."""

    DOCUMENT: ClassVar[str] = "document"

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_dict(cls: type[_D], doc: Any) -> _D:
        raise NotImplementedError

    def to_json(self, *, indent: int | None = 2) -> str:
        """The JSON document as text."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_json(cls: type[_D], text: str) -> _D:
        """Parse a JSON document (text, not a path; see :meth:`load`)."""
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParameterError(f"{cls.DOCUMENT} JSON is invalid: {exc}") from None
        return cls.from_dict(doc)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the JSON document to ``path`` atomically (never a half-written file)."""
        return write_text_atomic(path, self.to_json() + "\n")

    @classmethod
    def load(cls: type[_D], path: str | os.PathLike[str]) -> _D:
        """Read a JSON document from ``path``; errors name the file."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ParameterError(
                f"cannot read {cls.DOCUMENT} file {str(p)!r}: it does not exist"
            ) from None
        except OSError as exc:
            raise ParameterError(
                f"cannot read {cls.DOCUMENT} file {str(p)!r}: {exc.strerror or exc}"
            ) from None
        try:
            return cls.from_json(text)
        except ParameterError as exc:
            raise ParameterError(f"{p}: {exc}") from None
