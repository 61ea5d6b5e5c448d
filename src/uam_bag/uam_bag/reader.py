"""Read rosbag2 bags (MCAP or sqlite3) with ``rosbags``; every failure becomes a ``BagError``.

- ``read_raw(path, topics=None, start_ns=None)``: ``(RawRecord)`` iterator of serialized
  messages in timestamp order, with topic, type and offered QoS (for the player).
- ``read_bag(path, topics=None)``: ``(topic, t_ns, msgtype, msg)`` with ``msg`` the
  ``rosbags`` dataclass of the message (for evaluation and teaching).
- ``bag_info(path) -> BagInfo`` and ``format_info(info) -> str`` (for ``uam-bag info``).

Topic filters accept relative or absolute names (``image_moments`` == ``/image_moments``).
"""

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, List, NamedTuple, Optional, Sequence, Tuple, Union

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import get_types_from_msg

from uam_bag.errors import BagError
from uam_bag.writer import jazzy_typestore

PathLike = Union[str, Path]


def absolute_topic(name: str) -> str:
    """Return ``name`` with a leading slash (bags store fully qualified names)."""
    return name if name.startswith('/') else '/' + name


def _not_closed_hint(path: Path) -> Optional[str]:
    mcaps = sorted(path.glob('*.mcap'))
    if mcaps:
        return (f'no metadata.yaml but {mcaps[0].name} is there: the recorder was not '
                f'closed cleanly (killed?); run `uam-bag repair {path}`')
    return None


def check_bag_path(path: PathLike) -> Path:
    """Return ``path`` as a Path after checking it is a bag folder; raise ``BagError`` if not."""
    path = Path(path)
    if not path.exists():
        raise BagError(path, 'bag folder does not exist')
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        hint = _not_closed_hint(path)
        raise BagError(path, hint or 'not a rosbag2 folder (no metadata.yaml)')
    return path


@contextmanager
def open_reader(path: PathLike) -> Iterator[Reader]:
    """Open a bag with ``rosbags``; turn its errors into ``BagError`` naming the file."""
    path = check_bag_path(path)
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError, TypeError, AssertionError) as err:
        hint = ''
        if 'magic' in str(err) or 'footer' in str(err).lower():
            hint = f' (truncated? try `uam-bag repair {path}`)'
        raise BagError(path, f'cannot open the bag: {err}{hint}') from None
    try:
        yield reader
    finally:
        reader.close()


def _select(reader: Reader, path: Path, topics: Optional[Iterable[str]]) -> List[Connection]:
    conns = list(reader.connections)
    if topics is None:
        return conns
    wanted = {absolute_topic(t) for t in topics}
    known = {c.topic for c in conns}
    missing = sorted(wanted - known)
    if missing:
        raise BagError(path, f'topic(s) {", ".join(missing)} not in the bag '
                             f'(it has {", ".join(sorted(known)) or "none"})')
    return [c for c in conns if c.topic in wanted]


class RawRecord(NamedTuple):
    """One serialized message of a bag."""

    topic: str
    t_ns: int
    msgtype: str
    data: bytes
    qos: Tuple[Qos, ...]


def _iterate(reader: Reader, path: Path, conns: Sequence[Connection],
             start_ns: Optional[int]) -> Iterator[Tuple[Connection, int, bytes]]:
    try:
        for conn, t_ns, data in reader.messages(connections=conns, start=start_ns):
            yield conn, t_ns, data
    except (ReaderError, OSError, KeyError, ValueError, AssertionError) as err:
        raise BagError(path, f'corrupt data: {err}') from None
    except Exception as err:  # decompressors raise their own types (zstd, lz4)
        raise BagError(path, f'corrupt data: {type(err).__name__}: {err}') from None


def read_raw(path: PathLike, topics: Optional[Iterable[str]] = None,
             start_ns: Optional[int] = None) -> Iterator[RawRecord]:
    """Yield the serialized messages of ``topics`` (all if None) at or after ``start_ns``."""
    with open_reader(path) as reader:
        path = Path(path)
        conns = _select(reader, path, topics)
        for conn, t_ns, data in _iterate(reader, path, conns, start_ns):
            yield RawRecord(conn.topic, t_ns, conn.msgtype, bytes(data),
                            tuple(conn.ext.offered_qos_profiles))


def _typestore_for(conns: Sequence[Connection]):
    store = jazzy_typestore()
    extra = {}
    for conn in conns:
        if conn.msgtype not in store.fielddefs and conn.msgdef.data:
            extra.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    if extra:
        store.register(extra)
    return store


def read_bag(path: PathLike, topics: Optional[Iterable[str]] = None
             ) -> Iterator[Tuple[str, int, str, Any]]:
    """Yield ``(topic, t_ns, msgtype, msg)`` in timestamp order, ``msg`` deserialized.

    ``t_ns`` is the bag (receive) time; message header stamps are inside ``msg``.
    Raises ``BagError`` for a missing folder, unknown topics or corrupt data.
    """
    with open_reader(path) as reader:
        path = Path(path)
        conns = _select(reader, path, topics)
        try:
            store = _typestore_for(conns)
        except Exception as err:  # a malformed stored definition
            raise BagError(path, f'cannot parse a stored message definition: {err}') from None
        for conn, t_ns, data in _iterate(reader, path, conns, None):
            try:
                msg = store.deserialize_cdr(data, conn.msgtype)
            except Exception as err:
                raise BagError(path, f'{conn.topic} at t = {t_ns} ns: cannot deserialize '
                                     f'{conn.msgtype}: {err}') from None
            yield conn.topic, t_ns, conn.msgtype, msg


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    type_hash: str
    qos: Tuple[Qos, ...]


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag (``uam-bag info``)."""

    path: str
    storage: str
    files: Tuple[str, ...]
    message_count: int
    start_ns: int
    end_ns: int
    topics: Tuple[TopicSummary, ...]

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last message in seconds."""
        return max(0, self.end_ns - self.start_ns) * 1e-9 if self.message_count else 0.0


def bag_info(path: PathLike) -> BagInfo:
    """Return topics, types, counts and duration of a bag; raise ``BagError`` if unreadable."""
    with open_reader(path) as reader:
        topics = []
        for conn in sorted(reader.connections, key=lambda c: c.topic):
            topics.append(TopicSummary(conn.topic, conn.msgtype, int(conn.msgcount),
                                       str(conn.digest or ''),
                                       tuple(conn.ext.offered_qos_profiles)))
        files = tuple(sorted(p.name for p in Path(path).glob('*.mcap')))
        storage = 'mcap'
        if not files:
            files, storage = tuple(sorted(p.name for p in Path(path).glob('*.db3'))), 'sqlite3'
        count = int(reader.message_count)
        # rosbags reports end_time as last + 1 ns.
        end = int(reader.end_time) - 1 if count else 0
        start = int(reader.start_time) if count else 0
        return BagInfo(str(path), storage, files, count, start, end,
                       tuple(topics))


def _qos_text(qos: Sequence[Qos]) -> str:
    if not qos:
        return '-'
    q = qos[0]
    text = f'{q.reliability.name.lower()}/{q.durability.name.lower()}/depth {q.depth}'
    return text + (f' (+{len(qos) - 1})' if len(qos) > 1 else '')


def _ns_text(t_ns: int) -> str:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return f'{sec}.{nsec:09d}'


def format_info(info: BagInfo) -> str:
    """Return ``info`` as the text ``uam-bag info`` prints."""
    lines = [
        f'Bag:        {info.path}',
        f'Storage:    {info.storage} ({", ".join(info.files)})',
        f'Messages:   {info.message_count}',
        f'Duration:   {info.duration_s:.3f} s',
        f'Start:      {_ns_text(info.start_ns)} s',
        f'End:        {_ns_text(info.end_ns)} s',
        f'Topics:     {len(info.topics)}',
    ]
    width = max([len(t.name) for t in info.topics] + [5])
    twidth = max([len(t.msgtype) for t in info.topics] + [4])
    for t in info.topics:
        lines.append(f'  {t.name:<{width}}  {t.msgtype:<{twidth}}  {t.count:>8}  '
                     f'{_qos_text(t.qos)}')
    return '\n'.join(lines)
