"""Shared resources: the storage root all assets write under."""


from pathlib import Path

import dagster as dg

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

    def folder(self, *parts: str) -> Path:
        """A folder under the root, created."""
        out = self.base().joinpath(*parts)
        out.mkdir(parents=True, exist_ok=True)
        return out
