"""Shared resources: the storage root all assets write under."""


import base64
from pathlib import Path

import cv2
import dagster as dg
import numpy as np

from ..storage import default_storage_root


class StorageRoot(dg.ConfigurableResource):
    """Root folder for every generated output (``SYNTHSTAB_DATA`` or ``<repo>/data``)."""

    root: str = ""

    def base(self) -> Path:
        """The root folder (not created)."""
        return Path(self.root) if self.root else default_storage_root()

    def path(self, *parts: str) -> Path:
        """A path under the root, its parent folder created (for writing)."""
        out = self.base().joinpath(*parts)
        out.parent.mkdir(parents=True, exist_ok=True)
        return out

    def synthetic_video(self, profile: str, key: str) -> Path:
        """The folder of one synthetic video (not created): ``synthetic/<profile>/<key>``."""
        return self.base() / "synthetic" / profile / key

    def folder(self, *parts: str) -> Path:
        """A folder under the root, created."""
        out = self.base().joinpath(*parts)
        out.mkdir(parents=True, exist_ok=True)
        return out


def image_md(image_bgr: np.ndarray, title: str, *, quality: int = 80) -> dg.MetadataValue:
    """An inline JPEG for asset metadata (the Dagster UI renders Markdown images)."""
    ok, buf = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return dg.MetadataValue.md(f"![{title}](data:image/jpeg;base64,{base64.b64encode(buf.tobytes()).decode()})")


def png_md(png: bytes, title: str) -> dg.MetadataValue:
    """Inline PNG bytes (e.g. a matplotlib plot) for asset metadata."""
    return dg.MetadataValue.md(f"![{title}](data:image/png;base64,{base64.b64encode(png).decode()})")
