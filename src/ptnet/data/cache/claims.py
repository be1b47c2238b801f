"""The claims by which concurrent builders share the builds of a cache folder: one claim file
per shard (and one for the merge), taken by an exclusive create, kept fresh by a heartbeat and
taken over when its builder stopped."""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import uuid
from pathlib import Path

log = logging.getLogger(__name__)

HEARTBEAT_SECONDS = 10.0
"""How often a builder refreshes the mtime of its claims."""


STALE_SECONDS = 120.0
"""A claim whose heartbeat is older than this is taken over (its builder stopped)."""


POLL_SECONDS = 1.0
"""How often a builder waiting for shards (or the merge) of other builders looks again."""


class Claims:
    """This process's claims on the builds of a cache folder (files under ``claims/``), their
    heartbeat kept by a thread.

    A claim file holds ``{"host", "pid", "token"}``; it is taken with an exclusive create, and
    taken over (renamed aside first, so that only one taker wins) when it is stale: its builder
    ran on this host and its process is gone, or its mtime is older than
    :data:`STALE_SECONDS`.
    """

    def __init__(self, folder: Path):
        self.folder = folder
        self.folder.mkdir(parents=True, exist_ok=True)
        self.token = uuid.uuid4().hex
        self.held: set[Path] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True, name="cache-claims")
        self._thread.start()

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_SECONDS):
            with self._lock:
                for path in list(self.held):
                    try:
                        os.utime(path)
                    except FileNotFoundError:  # taken over as stale: our build still counts
                        self.held.discard(path)

    def is_stale(self, path: Path) -> bool:
        try:
            age = time.time() - path.stat().st_mtime
            owner = json.loads(path.read_text())
        except FileNotFoundError:
            return False
        except ValueError:  # being written (or written by a builder that died right then)
            return age > STALE_SECONDS
        if owner.get("host") == socket.gethostname() and not _process_alive(owner.get("pid")):
            return True
        return age > STALE_SECONDS

    def take(self, name: str) -> bool:
        """Claim ``name``; False if a live builder holds it."""
        path = self.folder / name
        for _ in range(2):
            try:
                descriptor = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                if not self.is_stale(path):
                    return False
                aside = path.with_name(f"{name}.stale-{self.token}")
                try:
                    path.rename(aside)
                except FileNotFoundError:
                    return False
                log.warning("%s: its builder stopped; taking its claim over", path)
                aside.unlink(missing_ok=True)
                continue
            owner = {"host": socket.gethostname(), "pid": os.getpid(), "token": self.token}
            with os.fdopen(descriptor, "w") as file:
                json.dump(owner, file)
            with self._lock:
                self.held.add(path)
            return True
        return False

    def release(self, name: str) -> None:
        path = self.folder / name
        with self._lock:
            self.held.discard(path)
        try:
            if json.loads(path.read_text()).get("token") == self.token:
                path.unlink()
        except (FileNotFoundError, ValueError):
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        for path in list(self.held):
            self.release(path.name)


def _process_alive(pid: object) -> bool:
    if not isinstance(pid, int):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True
