"""Crash-tolerant rosbag2 writer: MCAP storage, metadata version 9, built on ``rosbags``.

``rosbags``' MCAP writer keeps the open chunk in memory and only writes it when it passes
1 MiB, and it writes the summary, the footer and ``metadata.yaml`` only on ``close()``. A
killed recorder would therefore lose everything since the last full chunk and leave a file
without footer. ``BagWriter`` closes the pending chunk and flushes the file at least every
``flush_period_s`` (default 0.5 s), so after SIGKILL at most that much is lost;
``uam_bag.repair`` turns such a truncated file back into a complete bag.

A chunk holds whole messages only: one larger than the 1 MiB threshold (an image) gets a
chunk of its own, so chunks are always larger than the largest message in them.
"""

import os
from pathlib import Path
import time
from typing import Any, Callable, Dict, Optional, Sequence, Union

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import get_typestore, Stores

from uam_bag.errors import BagError

DEFAULT_FLUSH_PERIOD_S = 0.5
DEFAULT_MIN_FREE_BYTES = 64 * 2**20


def jazzy_typestore():
    """Return a fresh ``rosbags`` typestore with the ROS 2 Jazzy message definitions."""
    return get_typestore(Stores.ROS2_JAZZY)


def check_writable(path: Union[str, Path], min_free_bytes: int = DEFAULT_MIN_FREE_BYTES) -> Path:
    """Return ``path`` as a Path after checking a new bag folder can be created there.

    Raises ``BagError`` if the path exists, its parent is missing or unwritable, or the
    file system has less than ``min_free_bytes`` free.
    """
    path = Path(path)
    if path.exists():
        raise BagError(path, 'exists already; choose a new output folder (-o)')
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise BagError(path, f'parent folder {parent} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BagError(path, f'parent folder {parent} is not writable')
    try:
        stat = os.statvfs(parent)
    except OSError as err:
        raise BagError(path, f'cannot query free space: {err.strerror}') from None
    free = stat.f_bavail * stat.f_frsize
    if free < min_free_bytes:
        raise BagError(path, f'only {free / 2**20:.1f} MiB free on the disk, '
                             f'need at least {min_free_bytes / 2**20:.1f} MiB')
    return path


class BagWriter:
    """Write a rosbag2 MCAP bag that survives SIGKILL with at most ``flush_period_s`` lost.

    Usage: ``with BagWriter(path) as w: c = w.add_topic(...); w.write(c, t_ns, data)``.
    ``data`` is the CDR-serialized message exactly as received from the middleware.
    """

    def __init__(self, path: Union[str, Path], *,
                 flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 fsync: bool = False,
                 min_free_bytes: int = DEFAULT_MIN_FREE_BYTES,
                 clock: Callable[[], float] = time.monotonic,
                 typestore: Optional[Any] = None) -> None:
        if not flush_period_s > 0.0:
            raise BagError(path, f'flush_period_s = {flush_period_s!r} must be > 0')
        self.path = check_writable(path, min_free_bytes)
        self.flush_period_s = float(flush_period_s)
        self.fsync = bool(fsync)
        self._clock = clock
        self._typestore = typestore if typestore is not None else jazzy_typestore()
        self._writer: Optional[Writer] = None
        self._last_flush = clock()
        self.counts: Dict[str, int] = {}
        self.flushes = 0

    # -- life cycle -------------------------------------------------------------------------
    def open(self) -> 'BagWriter':
        """Create the bag folder and its MCAP file; raise ``BagError`` if that fails."""
        writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            writer.open()
        except (WriterError, OSError) as err:
            raise BagError(self.path, f'cannot create the bag: {err}') from None
        storage = writer.storage
        if not (hasattr(storage, 'close_chunk') and hasattr(storage, 'bio')
                and hasattr(storage, 'chunk')):
            writer.abort()
            raise BagError(self.path, 'this rosbags version has an MCAP writer without '
                                      'close_chunk/bio; periodic flushing is impossible')
        self._writer = writer
        self._flush_file()
        return self

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and footer, and ``metadata.yaml``."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            writer.close()
        except OSError as err:
            raise BagError(self.path, f'cannot finish the bag: {err.strerror}') from None

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        """Return True between ``open()`` and ``close()``."""
        return self._writer is not None

    # -- topics and messages ----------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str,
                  offered_qos_profiles: Sequence[Qos] = ()) -> Connection:
        """Register a topic of ``msgtype`` ('pkg/msg/Type'); return its connection.

        The message definition and the RIHS01 type hash come from the Jazzy typestore.
        Raises ``BagError`` for a type the typestore does not know.
        """
        writer = self._require_open()
        if msgtype not in self._typestore.fielddefs:
            raise BagError(self.path, f'topic {topic}: message type {msgtype!r} is not a '
                                      'ROS 2 Jazzy common_interfaces type')
        try:
            conn = writer.add_connection(topic, msgtype, typestore=self._typestore,
                                         offered_qos_profiles=list(offered_qos_profiles))
        except WriterError as err:
            raise BagError(self.path, f'topic {topic}: {err}') from None
        self.counts[topic] = 0
        return conn

    def write(self, connection: Connection, t_ns: int, data: Union[bytes, memoryview]) -> None:
        """Append one serialized message received at ``t_ns``; flush when the period is due."""
        writer = self._require_open()
        try:
            writer.write(connection, int(t_ns), data)
        except OSError as err:
            raise BagError(self.path, f'write failed: {err.strerror}') from None
        self.counts[connection.topic] = self.counts.get(connection.topic, 0) + 1
        self.flush_if_due()

    def flush_if_due(self) -> bool:
        """Flush when ``flush_period_s`` has passed since the last flush; return True if so."""
        if self._writer is None or self._clock() - self._last_flush < self.flush_period_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the pending chunk (if it holds anything) and push the file to the OS."""
        writer = self._require_open()
        storage = writer.storage
        try:
            if storage.chunk.bio.tell():
                storage.close_chunk()
            self._flush_file()
        except OSError as err:
            raise BagError(self.path, f'write failed: {err.strerror}') from None
        self.flushes += 1

    def _flush_file(self) -> None:
        bio = self._writer.storage.bio
        bio.flush()
        if self.fsync:
            os.fsync(bio.fileno())
        self._last_flush = self._clock()

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagError(self.path, 'the bag is not open')
        return self._writer
