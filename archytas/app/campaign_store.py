"""Where a campaign's run folders and table live: a local (or shared, mounted) folder, or any
fsspec URL (``s3://bucket/camp``, ``gcs://...``, ``sftp://host/path``, ``file:///shared/camp``).

A bench writes its run folder with plain files, so on a URL each run goes into a local scratch
folder on its worker (``<tmp>/archytas-campaign-<hash of the URL>/``) and is uploaded when it is
done, its ``campaign_result.json`` last; the table and the report are written locally by the
driver and uploaded the same way.  On a local path nothing is copied: runs write in place.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import socket
import tempfile
import threading
import time
from pathlib import Path


def is_url(out: str | Path) -> bool:
    return "://" in str(out)


class Store:
    """The campaign folder ``out``: relative paths (``run-s7/campaign_result.json``) in it."""

    def __init__(self, out: str | Path) -> None:
        self.url = str(out)
        if is_url(out):
            try:
                import fsspec
            except ImportError:  # pragma: no cover - fsspec comes with dask
                raise ValueError("a URL needs fsspec (pip install fsspec)") from None
            try:
                self.fs, self.root = fsspec.core.url_to_fs(self.url)
            except (ValueError, ImportError) as exc:
                raise ValueError(str(exc)) from None
            digest = hashlib.sha256(self.url.encode()).hexdigest()[:12]
            self.local = Path(tempfile.gettempdir()) / f"archytas-campaign-{digest}"
        else:
            self.fs, self.root = None, str(Path(out).resolve())
            self.local = Path(self.root)

    @property
    def remote(self) -> bool:
        return self.fs is not None

    def where(self, rel: str) -> str:
        """What a user is told: the path or URL of ``rel``."""
        if self.fs is None:
            return str(Path(self.root) / rel)
        return self.url.rstrip("/") + "/" + rel

    def _r(self, rel: str) -> str:
        return self.root.rstrip("/") + "/" + rel

    def mkdir(self) -> None:
        self.local.mkdir(parents=True, exist_ok=True)
        if self.fs is not None:
            self.fs.makedirs(self.root, exist_ok=True)

    def read_text(self, rel: str) -> str | None:
        try:
            if self.fs is None:
                return (Path(self.root) / rel).read_text()
            return self.fs.cat_file(self._r(rel)).decode()
        except (OSError, FileNotFoundError):
            return None

    def exists(self, rel: str) -> bool:
        if self.fs is None:
            return (Path(self.root) / rel).exists()
        return bool(self.fs.exists(self._r(rel)))

    def remove(self, rel: str) -> None:
        if self.fs is None:
            p = Path(self.root) / rel
            if p.exists():
                shutil.rmtree(p)
        elif self.fs.exists(self._r(rel)):
            self.fs.rm(self._r(rel), recursive=True)

    def add_attempt(self, run_name: str) -> int:
        """Record one attempt of ``run_name`` (a file per attempt: any filesystem can hold
        it); returns how many there have been."""
        tag = f"{time.time():.3f}-{socket.gethostname()}-{os.getpid()}-{threading.get_ident()}"
        rel = f".attempts/{run_name}/{tag}"
        if self.fs is None:
            d = Path(self.root) / ".attempts" / run_name
            d.mkdir(parents=True, exist_ok=True)
            (d / tag).write_text("")
            return len(list(d.iterdir()))
        self.fs.makedirs(self._r(f".attempts/{run_name}"), exist_ok=True)
        self.fs.pipe_file(self._r(rel), b"")
        return len(self.fs.ls(self._r(f".attempts/{run_name}"), detail=False))

    def attempts(self, run_name: str) -> int:
        if self.fs is None:
            d = Path(self.root) / ".attempts" / run_name
            return len(list(d.iterdir())) if d.exists() else 0
        p = self._r(f".attempts/{run_name}")
        return len(self.fs.ls(p, detail=False)) if self.fs.exists(p) else 0

    def upload(self, local_dir: Path, rel: str, last: str | None = None) -> None:
        """Copy ``local_dir``'s files to ``rel`` (``last``, a file name in it, after all the
        others); nothing to do on a local store."""
        if self.fs is None:
            return
        files = sorted(p for p in local_dir.rglob("*") if p.is_file())
        tail = [p for p in files if last is not None and p.name == last and
                p.parent == local_dir]
        for p in [p for p in files if p not in tail] + tail:
            self._put(p, f"{rel}/{p.relative_to(local_dir)}")

    def upload_files(self, names: list[str]) -> None:
        """Files of the local staging folder's top level to the same names in the store."""
        if self.fs is None:
            return
        for n in names:
            self._put(self.local / n, n)

    def _put(self, path: Path, rel: str) -> None:
        if self.fs is None:
            return
        target = self._r(rel)
        self.fs.makedirs(target.rsplit("/", 1)[0], exist_ok=True)
        self.fs.put_file(str(path), target)
