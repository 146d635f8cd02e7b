"""Read rosbag2 MCAP bags (this project's writer, rosbag2's MCAP storage, rosbags' writer).

``BagReader(path)`` takes a bag folder (``metadata.yaml`` + ``*.mcap``) or a single ``.mcap``
file and gives the topics (type, count, recorded QoS offers, type hash, schema text) and the
messages in log-time order as :class:`BagMessage` (topic, type, log_time_ns, publish_time_ns,
CDR bytes).  ``messages(deserialize=True)`` also gives the rclpy message object; a topic whose
type is not installed here is then skipped with one warning.

Every problem with the input is a :class:`BagError` whose text is one line: missing path, empty
file, not an MCAP file, an MCAP file that is not a ROS 2 bag, a truncated file (a writer that was
killed: ``bev bag repair`` recovers it), a corrupt chunk, an unsupported storage (sqlite3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import logging
import os
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional, Union
import warnings

import yaml

from bev_energy_model.bag import qos as qosmod
from bev_energy_model.bag import schema

MCAP_MAGIC = b'\x89MCAP0\r\n'
_log = logging.getLogger('bev_energy_model.bag')


class BagError(Exception):
    """A bag that cannot be read; the message is one line, meant for the user."""


class UnknownTypeWarning(UserWarning):
    """A topic whose message type is not installed here was skipped."""


@dataclass
class TopicInfo:
    """One topic of a bag: name, type, message count, the recorded QoS profiles and schema."""

    name: str
    type: str
    count: int = 0
    qos_profiles: List[Dict[str, Any]] = field(default_factory=list)
    type_hash: str = ''
    schema_encoding: str = ''
    schema_text: str = ''
    channel_ids: List[int] = field(default_factory=list)


@dataclass
class BagMessage:
    """One recorded message: topic, type, log and publish time [ns], CDR bytes (``msg`` once
    deserialized); unpacks as (topic, type, log_time_ns, publish_time_ns, data)."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0
    msg: Any = None

    def __iter__(self):  # (topic, type, log_time_ns, publish_time_ns, data)
        return iter((self.topic, self.type, self.log_time_ns, self.publish_time_ns, self.data))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().replace('\n', ' ') or type(exc).__name__
    return text if len(text) < 300 else text[:297] + '...'


def find_mcap(path: Union[str, os.PathLike]) -> Path:
    """The MCAP file of a bag folder (or the file itself); BagError when there is none, when
    metadata.yaml names a file outside the folder (never read), or when a folder without
    metadata.yaml holds several .mcap files (which one is the bag is unknown)."""
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or folder')
    if p.is_file():
        return p
    if not p.is_dir():
        raise BagError(f'{p}: not a file or folder')
    meta = p / 'metadata.yaml'
    if meta.is_file():
        info = read_metadata(p)
        storage = info.get('storage_identifier', 'mcap')
        if storage != 'mcap':
            raise BagError(f'{p}: storage {storage!r} is not supported (only mcap bags are)')
        files = metadata_files(p, info)
        if len(files) > 1:
            _log.warning('%s: split bag with %d files; only the first is read', p, len(files))
        if files:
            f = files[0]
            if f.is_file():
                return f
            if f.with_name(f.name + '.zstd').exists() or f.name.endswith('.zstd'):
                raise BagError(f'{p}: file-compressed bags are not supported')
            raise BagError(f'{p}: metadata.yaml names {f.name}, which is missing')
    mcaps = sorted(q for q in p.glob('*.mcap') if q.is_file())
    if not mcaps:
        if any(p.glob('*.db3')):
            raise BagError(f'{p}: storage sqlite3 is not supported (only mcap bags are)')
        raise BagError(f'{p}: not a bag folder (no .mcap file)')
    if len(mcaps) > 1:
        raise BagError(
            f'{p}: no metadata.yaml and {len(mcaps)} .mcap files '
            f'({", ".join(q.name for q in mcaps[:4])}): name the file of the bag'
        )
    return mcaps[0]


def metadata_files(folder: Union[str, os.PathLike], info: Dict[str, Any]) -> List[Path]:
    """The files a bag's metadata names (``relative_file_paths``, ``files[].path``), in order,
    each once.  Each must be a plain file name inside ``folder`` (rosbag2's older
    ``<bag>/<file>`` form is taken as ``<file>``); an absolute path, ``..``, a sub-folder, or a
    name that resolves (symlink) outside the folder is a BagError: such a file is never read, and
    never deleted by ``--overwrite``."""
    f = Path(folder)
    names: List[Any] = list(info.get('relative_file_paths') or [])
    for entry in info.get('files') or []:
        if isinstance(entry, dict) and 'path' in entry:
            names.append(entry['path'])
    root = f.resolve()
    out: List[Path] = []
    for raw in names:
        if not isinstance(raw, str) or not raw.strip() or '\x00' in raw:
            raise BagError(f'{f}/metadata.yaml: file name {raw!r} is not a file name')
        parts = Path(raw).parts
        if len(parts) == 2 and parts[0] == f.name and not Path(raw).is_absolute():
            parts = parts[1:]  # rosbag2 < Humble wrote <bag>/<file>
        if len(parts) != 1 or parts[0] in ('.', '..') or Path(raw).is_absolute():
            raise BagError(
                f'{f}/metadata.yaml names {raw!r}, which is not a file inside the bag folder '
                '(refused: not read, never deleted)'
            )
        path = f / parts[0]
        real = path.resolve()
        if real.parent != root and (path.exists() or path.is_symlink()):
            raise BagError(
                f'{f}/metadata.yaml names {raw!r}, which resolves to {real}, outside the bag '
                'folder (refused: not read, never deleted)'
            )
        if path not in out:
            out.append(path)
    return out


#: metadata.yaml larger than this is refused before it is read (rosbag2 writes a few kB)
METADATA_MAX_BYTES = 16 << 20


def read_metadata(folder: Union[str, os.PathLike]) -> Dict[str, Any]:
    """``metadata.yaml`` -> the rosbag2_bagfile_information mapping; BagError when unreadable,
    not a regular file (a FIFO is never opened: it would block), larger than
    METADATA_MAX_BYTES, or expanding to more than ``core.safe_yaml.MAX_NODES`` values (an alias
    bomb is refused before any object is built)."""
    from bev_energy_model.core import safe_yaml
    from bev_energy_model.core.files import read_input_bytes

    path = Path(folder) / 'metadata.yaml'
    try:
        text = read_input_bytes(path, 'bag metadata file', METADATA_MAX_BYTES, BagError).decode(
            'utf-8'
        )
        data, _ = safe_yaml.parse(text, yaml12=False)  # YAML 1.1, as rosbag2 writes it
    except (OSError, UnicodeDecodeError, yaml.YAMLError, safe_yaml.YamlError) as exc:
        raise BagError(f'{path}: unreadable metadata ({_one_line(exc)})') from None
    if not isinstance(data, dict) or not isinstance(data.get('rosbag2_bagfile_information'), dict):
        raise BagError(f'{path}: not a rosbag2 metadata file')
    return data['rosbag2_bagfile_information']


class BagReader:
    """A rosbag2 MCAP bag open for reading (see the module doc).  Use as a context manager or
    call :meth:`close`."""

    def __init__(self, path: Union[str, os.PathLike]):
        from mcap.reader import NonSeekingReader, SeekingReader

        self.path = Path(path)
        self.file = find_mcap(self.path)
        self.metadata: Optional[Dict[str, Any]] = None
        if self.path.is_dir() and (self.path / 'metadata.yaml').is_file():
            self.metadata = read_metadata(self.path)
        size = self.file.stat().st_size
        if size == 0:
            raise BagError(f'{self.file}: empty file')
        self._fh = open(self.file, 'rb')
        try:
            head = self._fh.read(len(MCAP_MAGIC))
            if head != MCAP_MAGIC:
                if head.startswith(b'SQLite f'):
                    raise BagError(f'{self.file}: an sqlite3 bag; only mcap bags are supported')
                if head.startswith(b'#ROSBAG'):
                    raise BagError(f'{self.file}: a ROS 1 bag; only ROS 2 mcap bags are supported')
                raise BagError(f'{self.file}: not an MCAP file')
            self._fh.seek(max(0, size - len(MCAP_MAGIC)))
            if size < 2 * len(MCAP_MAGIC) + 9 + 20 or self._fh.read() != MCAP_MAGIC:
                raise BagError(
                    f'{self.file}: truncated (no footer; the writer did not finish '
                    'it) - recover it with: bev bag repair ' + str(self.path)
                )
            self._fh.seek(0)
            try:
                self._mcap = SeekingReader(self._fh, validate_crcs=True)
                header = self._mcap.get_header()
                self._summary = self._mcap.get_summary()
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - mcap raises many kinds on corrupt input
                raise BagError(f'{self.file}: corrupt MCAP file ({_one_line(exc)})') from None
            if header.profile != 'ros2':
                raise BagError(
                    f'{self.file}: an MCAP file with profile {header.profile!r}, '
                    'not a ROS 2 bag (profile ros2)'
                )
            self.library = header.library
            self._NonSeeking = NonSeekingReader
            self._load_topics()
        except BaseException:
            self._fh.close()
            raise

    # -- topics ---------------------------------------------------------------------------------
    def _load_topics(self):
        self.topics: Dict[str, TopicInfo] = {}
        self._channel_topic: Dict[int, TopicInfo] = {}
        if self._summary is not None:
            schemas = self._summary.schemas
            channels = self._summary.channels
            stats = self._summary.statistics
            counts = dict(stats.channel_message_counts) if stats is not None else None
        else:
            schemas, channels, counts = {}, {}, None
        if counts is None:
            counts = {}
            schemas, channels = self._scan(schemas, channels, counts)
        self.start_ns: Optional[int] = None
        self.end_ns: Optional[int] = None
        if (
            self._summary is not None
            and self._summary.statistics is not None
            and self._summary.statistics.message_count
        ):
            self.start_ns = self._summary.statistics.message_start_time
            self.end_ns = self._summary.statistics.message_end_time
        elif self._scan_times is not None:
            self.start_ns, self.end_ns = self._scan_times
        for cid, ch in sorted(channels.items()):
            sc = schemas.get(ch.schema_id)
            type_name = sc.name if sc is not None else ''
            try:
                type_name = schema.canonical(type_name)
            except schema.SchemaError:
                pass
            info = self.topics.get(ch.topic)
            if info is None:
                info = TopicInfo(
                    ch.topic,
                    type_name,
                    qos_profiles=qosmod.parse(ch.metadata.get('offered_qos_profiles')),
                    type_hash=ch.metadata.get('topic_type_hash', ''),
                    schema_encoding=sc.encoding if sc is not None else '',
                    schema_text=sc.data.decode('utf-8', 'replace') if sc is not None else '',
                )
                self.topics[ch.topic] = info
            info.channel_ids.append(cid)
            info.count += counts.get(cid, 0)
            self._channel_topic[cid] = info
        if self.metadata:
            for t in self.metadata.get('topics_with_message_count') or []:
                tm = t.get('topic_metadata', {})
                info = self.topics.get(tm.get('name'))
                if info is not None:
                    if not info.qos_profiles:
                        info.qos_profiles = qosmod.parse(tm.get('offered_qos_profiles'))
                    if not info.type_hash:
                        info.type_hash = tm.get('type_description_hash', '') or ''

    _scan_times = None

    def _scan(self, schemas, channels, counts):
        """No summary statistics: one linear pass to count."""
        schemas, channels = dict(schemas), dict(channels)
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        self._fh.seek(0)
        lo = hi = None
        try:
            for rec in StreamReader(self._fh, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                    lo = rec.log_time if lo is None else min(lo, rec.log_time)
                    hi = rec.log_time if hi is None else max(hi, rec.log_time)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f'{self.file}: corrupt MCAP file ({_one_line(exc)})') from None
        self._scan_times = (lo, hi) if lo is not None else None
        return schemas, channels

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def duration_ns(self) -> int:
        return 0 if self.start_ns is None else self.end_ns - self.start_ns

    @property
    def has_summary(self) -> bool:
        return self._summary is not None

    # -- messages -------------------------------------------------------------------------------
    def messages(
        self,
        topics: Optional[Iterable[str]] = None,
        start_ns: Optional[int] = None,
        deserialize: bool = False,
        log_time_order: bool = True,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (ties in file order).  ``topics``: only these;
        ``start_ns``: only log times >= it.  ``deserialize``: also set ``.msg``; topics whose type
        is not installed are skipped with a warning (UnknownTypeWarning).
        ``log_time_order=False``: in file order instead (no merge of the chunks: faster, for a
        reader that orders by stamp itself)."""
        wanted = None if topics is None else set(topics)
        classes: Dict[str, Any] = {}
        skipped = set()
        if deserialize:
            from rclpy.serialization import deserialize_message

            for info in self.topics.values():
                if wanted is not None and info.name not in wanted:
                    continue
                try:
                    classes[info.name] = schema.message_class(info.type)
                except schema.SchemaError as exc:
                    skipped.add(info.name)
                    warnings.warn(
                        f'{self.file}: topic {info.name} skipped: {exc}',
                        UnknownTypeWarning,
                        stacklevel=2,
                    )
        if self._summary is not None and self._summary.chunk_indexes:
            source = self._mcap.iter_messages(
                topics=sorted(wanted) if wanted is not None else None,
                starting_at=start_ns,
                log_time_order=log_time_order,
            )
        else:
            self._fh.seek(0)
            source = self._NonSeeking(self._fh, validate_crcs=True).iter_messages(
                topics=sorted(wanted) if wanted is not None else None,
                log_time_order=log_time_order,
                starting_at=start_ns,
            )
        try:
            for _sc, _ch, m in source:
                info = self._channel_topic.get(m.channel_id)
                if info is None or info.name in skipped:
                    continue
                bm = BagMessage(
                    info.name, info.type, m.log_time, m.publish_time, m.data, m.sequence
                )
                if deserialize:
                    try:
                        bm.msg = deserialize_message(m.data, classes[info.name])
                    except Exception as exc:  # noqa: BLE001
                        raise BagError(
                            f'{self.file}: message on {info.name} at {m.log_time} ns does '
                            f'not deserialize as {info.type} ({_one_line(exc)})'
                        ) from None
                yield bm
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - CRC, decompression, truncated record...
            raise BagError(
                f'{self.file}: corrupt data ({type(exc).__name__}: {_one_line(exc)})'
            ) from None

    def close(self):
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_messages(path, topics=None, deserialize=False) -> Iterator[BagMessage]:
    """Convenience generator over :meth:`BagReader.messages`."""
    with BagReader(path) as r:
        yield from r.messages(topics=topics, deserialize=deserialize)


def _custom_data(r: BagReader) -> Dict[str, str]:
    """The bag's metadata custom_data: metadata.yaml's, else the MCAP file's rosbag2 record."""
    custom = (r.metadata or {}).get('custom_data')
    if isinstance(custom, dict):
        return {str(k): str(v) for k, v in custom.items()}
    try:
        for rec in r._mcap.iter_metadata():
            if rec.name == 'rosbag2' and 'serialized_metadata' in rec.metadata:
                data = yaml.safe_load(rec.metadata['serialized_metadata'])
                if isinstance(data, dict):
                    data = data.get('rosbag2_bagfile_information', data)
                    custom = data.get('custom_data')
                    if isinstance(custom, dict):
                        return {str(k): str(v) for k, v in custom.items()}
    except Exception:  # noqa: BLE001 - a damaged metadata record only loses this line
        pass
    return {}


def log_time_base(r: BagReader) -> tuple:
    """(code, description) of the time base of the bag's log times; code None when the bag
    does not say (a rosbag2 recording: the reception time, or /clock under sim time)."""
    from bev_energy_model.bag.writer import LOG_TIME_BASES, LOG_TIME_KEY

    code = _custom_data(r).get(LOG_TIME_KEY)
    if code in LOG_TIME_BASES:
        return code, LOG_TIME_BASES[code]
    if code:
        return code, f'{code} (unknown)'
    return None, 'not stated (rosbag2 records the reception time; under sim time, /clock)'


def info(path) -> Dict[str, Any]:
    """Topics, counts and times of a bag (what ``bev bag info`` prints)."""
    with BagReader(path) as r:
        return {
            'log_time': log_time_base(r),
            'path': str(r.path),
            'file': str(r.file),
            'library': r.library,
            'message_count': r.message_count,
            'start_ns': r.start_ns,
            'end_ns': r.end_ns,
            'duration_s': r.duration_ns * 1e-9,
            'indexed': r.has_summary,
            'metadata_yaml': r.metadata is not None,
            'topics': [
                {'name': t.name, 'type': t.type, 'count': t.count, 'type_hash': t.type_hash}
                for t in r.topics.values()
            ],
        }
