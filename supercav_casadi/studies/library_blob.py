"""A compiled library carried to a batch worker as bytes, checked against its build record.

Used by :mod:`.batch` (which re-exports :class:`LibraryBlob`) so that a Dask
worker needs the package but neither the checkout nor a C compiler.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .. import verify

__all__ = ["LibraryBlob"]


class LibraryBlob:
    """A compiled library as bytes with its build record, to install in a worker's cache (see the module docstring).

    Made on the client from a library that matches its record; the worker
    checks the bytes against the record again before writing them.
    """

    def __init__(self, path: str | Path):
        path = Path(path)
        self.name = path.name
        self.record = verify.read_record(path)
        self.data = verify.verify(path, record=self.record)
        self.sha256 = self.record["sha256"]

    def install(self, folder: str | Path | None = None) -> Path:
        """Write the library and its record into ``folder`` (default the worker's closed-loop
        cache, made private) unless a library matching the record is there already."""
        # deferred: build imports CasADi; batch imports this module, and the CLI's --scheduler check imports batch
        from ..build import cache_folder

        folder = verify.secure_folder(folder, "the worker's compiled-code folder") if folder is not None \
            else cache_folder("closed_loop")
        lib = folder / self.name
        try:
            verify.verify(lib, record=self.record)
            if verify.read_record(lib).get("sha256") == self.sha256:
                return lib
        except verify.Untrusted:
            pass
        if hashlib.sha256(self.data).hexdigest() != self.sha256 or len(self.data) != self.record["bytes"]:
            raise verify.Untrusted(lib, "the library sent to this worker does not match its build record")
        verify.atomic_bytes(lib, self.data)  # the library first, its record after
        verify.atomic_bytes(verify.record_path(lib), (json.dumps(self.record, indent=1) + "\n").encode())
        return lib
