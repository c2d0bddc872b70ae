"""Shared resources: the storage root all assets write under."""


from pathlib import Path

import dagster as dg

from ..storage import default_storage_root


class StorageRoot(dg.ConfigurableResource):
    """Root folder for every generated output (``SYNTHSTAB_DATA`` or ``<repo>/data``)."""

    root: str = ""

    def path(self, *parts: str) -> Path:
        base = Path(self.root) if self.root else default_storage_root()
        out = base.joinpath(*parts)
        out.parent.mkdir(parents=True, exist_ok=True)
        return out
