"""Repair a rosbag2 MCAP bag whose recorder died: recover every complete record.

A recorder killed with SIGKILL (or a full disk, a power cut) leaves an MCAP file without its
summary and footer, and no ``metadata.yaml``. ``repair_bag`` scans the file record by record
from the start: schemas, channels, messages and chunks that are complete (a chunk's
decompressed size and optional CRC must match) are kept; the scan stops at the first
incomplete or damaged record. The recovered messages are written to a new, complete bag
(MCAP with summary, footer and ``metadata.yaml`` version 9, type hashes recomputed from the
stored definitions); the damaged file is kept beside it as ``<name>.mcap.damaged``.
"""

from dataclasses import dataclass
import mmap
from pathlib import Path
import shutil
import struct
import tempfile
from typing import Dict, List, Optional, Tuple, Union

from rosbags.rosbag2.storage_mcap import decompress, get_qos
from rosbags.typesys import get_types_from_msg

from uam_bag.errors import BagError
from uam_bag.writer import BagWriter, DEFAULT_MIN_FREE_BYTES, jazzy_typestore

MAGIC = b'\x89MCAP0\r\n'
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_DATA_END = 0x0F


@dataclass(frozen=True)
class McapSchema:
    """A schema record: message type name, encoding and definition text."""

    name: str
    encoding: str
    data: str


@dataclass(frozen=True)
class McapChannel:
    """A channel record: topic, type (via the schema), encoding and metadata bytes."""

    topic: str
    schema_id: int
    encoding: str
    metadata: bytes


@dataclass(frozen=True)
class ScanResult:
    """What a record-by-record scan of an MCAP file recovered."""

    schemas: Dict[int, McapSchema]
    channels: Dict[int, McapChannel]
    messages: List[Tuple[int, int, bytes]]   # (channel id, log time ns, data)
    chunks: int
    complete: bool          # the scan reached the data-end record or the footer
    valid_bytes: int        # offset after the last record that was kept
    file_bytes: int
    problem: str            # why the scan stopped early ('' if complete)


class _Buf:
    """Bounds-checked little-endian reader over a bytes-like object."""

    def __init__(self, data, start: int = 0, end: Optional[int] = None) -> None:
        self.data = data
        self.pos = start
        self.end = len(data) if end is None else end

    def take(self, n: int):
        if n < 0 or self.pos + n > self.end:
            raise ValueError('record runs past its end')
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack('<H', self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack('<I', self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack('<Q', self.take(8))[0]

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode('utf-8')

    def blob(self) -> bytes:
        return bytes(self.take(self.u32()))


def _parse_records(data, start: int, end: int, out: dict, nested: bool) -> Tuple[int, str]:
    """Parse records in ``data[start:end]`` into ``out``; return (stop offset, problem)."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            return pos, f'truncated record header at byte {pos}'
        op = data[pos]
        length = struct.unpack('<Q', data[pos + 1:pos + 9])[0]
        body_start, body_end = pos + 9, pos + 9 + length
        if body_end > end:
            return pos, f'truncated record (opcode 0x{op:02x}) at byte {pos}'
        body = _Buf(data, body_start, body_end)
        try:
            if op == _OP_SCHEMA:
                sid = body.u16()
                out['schemas'][sid] = McapSchema(body.string(), body.string(), body.string())
            elif op == _OP_CHANNEL:
                cid = body.u16()
                sid = body.u16()
                out['channels'][cid] = McapChannel(body.string(), sid, body.string(),
                                                   body.blob())
            elif op == _OP_MESSAGE:
                cid = body.u16()
                body.u32()
                log_time = body.u64()
                body.u64()
                out['messages'].append((cid, log_time, bytes(body.take(body_end - body.pos))))
            elif op == _OP_CHUNK and not nested:
                body.u64()
                body.u64()
                size = body.u64()
                crc = body.u32()
                compression = body.string()
                raw = decompress(bytes(body.take(body.u64())), compression, size, crc)
                inner = {'schemas': {}, 'channels': {}, 'messages': []}
                stop, problem = _parse_records(raw, 0, len(raw), inner, True)
                if problem:
                    return pos, f'damaged chunk at byte {pos}: {problem}'
                for key in ('schemas', 'channels'):
                    out[key].update(inner[key])
                out['messages'].extend(inner['messages'])
                out['chunks'] += 1
            elif op in (_OP_DATA_END, _OP_FOOTER) and not nested:
                out['complete'] = True
                return body_end, ''
        except Exception as err:  # decompressors and utf-8 raise their own types
            return pos, f'damaged record (opcode 0x{op:02x}) at byte {pos}: {err}'
        pos = body_end
    return pos, ''


def scan_mcap(path: Union[str, Path]) -> ScanResult:
    """Scan an MCAP file from its start; raise ``BagError`` if it is not an MCAP file at all."""
    path = Path(path)
    try:
        with path.open('rb') as fh:
            size = path.stat().st_size
            if size < len(MAGIC) + 9:
                raise BagError(path, f'only {size} bytes: not an MCAP file (or empty)')
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
                if data[:8] != MAGIC:
                    raise BagError(path, 'not an MCAP file (bad magic)')
                if data[8] != _OP_HEADER:
                    raise BagError(path, 'not an MCAP file (no header record)')
                out = {'schemas': {}, 'channels': {}, 'messages': [], 'chunks': 0,
                       'complete': False}
                stop, problem = _parse_records(data, 8, size, out, False)
    except OSError as err:
        raise BagError(path, f'cannot read: {err.strerror}') from None
    if not out['complete'] and not problem:
        problem = 'file ends without data-end record or footer'
    return ScanResult(out['schemas'], out['channels'], out['messages'], out['chunks'],
                      out['complete'], stop, size, problem)


@dataclass(frozen=True)
class RepairReport:
    """Outcome of ``repair_bag``."""

    path: str
    messages: int
    chunks: int
    topics: Dict[str, int]
    bytes_dropped: int
    problem: str
    backup: str


def _find_mcap(path: Path) -> Path:
    if not path.exists():
        raise BagError(path, 'bag folder does not exist')
    if path.is_file():
        raise BagError(path, 'give the bag folder, not the file')
    mcaps = sorted(path.glob('*.mcap'))
    if not mcaps:
        raise BagError(path, 'no .mcap file in the folder')
    if len(mcaps) > 1:
        raise BagError(path, f'{len(mcaps)} .mcap files; repair handles one-file bags')
    return mcaps[0]


def repair_bag(path: Union[str, Path], force: bool = False,
               min_free_bytes: int = DEFAULT_MIN_FREE_BYTES) -> RepairReport:
    """Rewrite a bag whose MCAP file was truncated into a complete bag; return a report.

    Refuses (``BagError``) a bag that is already complete unless ``force`` is set, a folder
    without an MCAP file, and a file that has no readable record at all.
    """
    path = Path(path)
    mcap = _find_mcap(path)
    scan = scan_mcap(mcap)
    if scan.complete and (path / 'metadata.yaml').is_file() and not force:
        raise BagError(path, 'the bag is complete; nothing to repair (use --force to rewrite)')
    if not scan.channels:
        raise BagError(mcap, f'no channel survived ({scan.problem}); nothing to recover')
    store = jazzy_typestore()
    extra = {}
    for ch in scan.channels.values():
        schema = scan.schemas.get(ch.schema_id)
        if schema is None:
            raise BagError(mcap, f'channel {ch.topic} refers to a missing schema')
        if schema.name not in store.fielddefs and schema.encoding == 'ros2msg':
            extra.update(get_types_from_msg(schema.data, schema.name))
    if extra:
        store.register(extra)

    tmpdir = Path(tempfile.mkdtemp(prefix='.repair-', dir=path))
    try:
        out = BagWriter(tmpdir / path.name, min_free_bytes=min_free_bytes, typestore=store)
        topics: Dict[str, int] = {}
        with out:
            conns = {}
            for cid, ch in sorted(scan.channels.items()):
                msgtype = scan.schemas[ch.schema_id].name
                conns[cid] = out.add_topic(ch.topic, msgtype, get_qos(ch.metadata))
                topics[ch.topic] = 0
            for cid, t_ns, data in sorted(scan.messages, key=lambda m: m[1]):
                if cid in conns:
                    out.write(conns[cid], t_ns, data)
                    topics[conns[cid].topic] += 1
        backup = mcap.with_name(mcap.name + '.damaged')
        mcap.replace(backup)
        new_dir = tmpdir / path.name
        for item in new_dir.iterdir():
            item.replace(path / item.name)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return RepairReport(str(path), sum(topics.values()), scan.chunks, topics,
                        scan.file_bytes - scan.valid_bytes, scan.problem, str(backup))
