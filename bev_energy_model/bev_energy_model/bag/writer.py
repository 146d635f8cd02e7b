"""rosbag2 bag writer (MCAP storage, metadata version 9, as ROS 2 Jazzy writes it).

A bag is a folder ``<bag>/`` holding ``<bag>_0.mcap`` and, once closed, ``metadata.yaml``.  The
MCAP file has the ``ros2`` profile, one ``ros2msg`` schema per type (the full definition, see
:mod:`.schema`), one ``cdr`` channel per topic with the metadata ``offered_qos_profiles`` and
``topic_type_hash``, zstd-compressed chunks (1 MiB by default) with message indexes, and a
summary (schemas, channels, statistics, chunk indexes, summary offsets).  Like rosbag2 the file
also carries a ``rosbag2`` metadata record with the serialized metadata.

``log_time`` is the receive time, ``publish_time`` the header stamp when the type starts with a
``std_msgs/Header`` (else the receive time).  Every finished chunk goes to the OS at once (the
file is unbuffered) and :meth:`BagWriter.flush` closes the open chunk early, so a writer that is
killed loses at most the chunk it was filling (not fsync'ed: a power loss can lose more).

Where a bag may be written is :mod:`.paths`' call: a new or empty folder, or (``overwrite``) a
bag folder, of which only the files its metadata names are replaced -- the new bag is written
into a staging folder inside it and moved in by :meth:`BagWriter.close`, so until then the old
bag stays complete.  A file there that the old bag does not own is never replaced (the new file
gets another name).

A write that fails (disk full, quota, I/O error: any OSError of the file) stops the writer at
once: the file is cut back to the end of the last chunk written completely, and the first and
every later :meth:`BagWriter.write` raises :class:`BagWriteError` (no half-written bag grows
behind the error).  :meth:`BagWriter.close` then finishes that file in place
(:mod:`.truncated`: summary and footer from what the file holds, a few KiB) and writes
metadata.yaml with those counts, so the bag reads normally up to the last complete chunk; what
the failed chunk held is lost and counted (``lost_on_failure``).  A failed overwrite is not
moved over the old bag: it stays in its staging folder and the old bag stays as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import time
from typing import Any, Dict, Iterable, List, Optional, Union

from mcap.writer import CompressionType, IndexType, Writer
import yaml

from bev_energy_model.bag import paths, schema
from bev_energy_model.bag import qos as qosmod
from bev_energy_model.bag.cdr import header_stamp_ns

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'

#: metadata ``custom_data`` key that says which time base the log times are, and its values
#: (the recorder's ``log_time`` parameter; ``bev import-tum`` writes the trip's own time)
LOG_TIME_KEY = 'bev_energy.log_time'
LOG_TIME_BASES = {
    'receive_system_clock': 'reception time, system clock (as rosbag2)',
    'receive_sim_time': 'reception time, sim time from /clock (as rosbag2 under sim time)',
    'header_stamp': "header stamps: the data's own time",
}


def _library() -> str:
    try:
        from importlib.metadata import version

        mcap_v = version('mcap')
    except Exception:  # noqa: BLE001
        mcap_v = '?'
    try:
        from bev_energy_model import __version__ as ours
    except Exception:  # noqa: BLE001
        ours = '?'
    return f'bev-energy {ours} bag writer; mcap-python {mcap_v}'


class BagWriteError(OSError):
    """Writing the bag failed (disk full, ...); the writer has stopped (see the module doc)."""


class _Unbuffered:
    """A file whose every write() is an os.write (mcap wraps a RawIOBase in a BufferedWriter,
    which would keep finished chunks in memory)."""

    def __init__(self, path: Path):
        # read too: finishing a cut file reads its record headers back (truncated.scan)
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    @property
    def fd(self) -> int:
        return self._fd

    def truncate(self, pos: int) -> None:
        """Cut the file at ``pos`` and write on from there."""
        os.ftruncate(self._fd, pos)
        os.lseek(self._fd, pos, os.SEEK_SET)
        self._pos = pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _Topic:
    """A registered topic: channel, recorded QoS offers, type hash, whether its type starts
    with a header (publish time = the stamp), messages written, next MCAP sequence."""

    name: str
    type: str
    channel_id: int
    qos_profiles: List[Dict[str, Any]]
    type_hash: str
    header: bool
    count: int = 0
    sequence: int = 0


class BagWriter:
    """Write a rosbag2 MCAP bag.

    >>> with BagWriter('out_bag') as w:
    ...     w.add_topic('drive_sample', 'bev_msgs/msg/DriveSample')
    ...     w.write_msg('drive_sample', msg, log_time_ns)
    """

    def __init__(
        self,
        path: Union[str, os.PathLike],
        *,
        chunk_size: int = 1 << 20,
        compression: str = 'zstd',
        overwrite: bool = False,
        custom_data: Optional[Dict[str, str]] = None,
        file_name: Optional[str] = None,
    ):
        comp = {
            'zstd': CompressionType.ZSTD,
            'lz4': CompressionType.LZ4,
            'none': CompressionType.NONE,
            '': CompressionType.NONE,
        }.get(compression)
        if comp is None:
            raise ValueError(f'compression must be zstd, lz4 or none, not {compression!r}')
        self.custom_data = dict(custom_data or {})
        # what may be written there and what an overwrite may replace (bag.paths: only the
        # files the old bag's metadata names; a staging folder until the new bag is complete)
        self._output = paths.check_bag_output(path, overwrite=overwrite, option='bag folder')
        self.path = self._output.path
        self.file_name = self._output.free_name(file_name or f'{self.path.name}_0.mcap')
        self._dir = self._output.begin()
        self.file_path = self._dir / self.file_name
        try:
            self._file = _Unbuffered(self.file_path)
        except OSError:
            if self._dir != self.path:
                self._dir.rmdir()
            raise
        self._mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=comp,
            index_types=IndexType.ALL,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
            enable_crcs=True,
            enable_data_crcs=True,  # DataEnd's data-section CRC, as rosbag2's writer has it
        )
        self._mcap.start(profile=PROFILE, library=_library())
        self._schemas: Dict[str, int] = {}
        self._schema_records: List[Any] = []
        self._channel_records: List[Any] = []
        self._topics: Dict[str, _Topic] = {}
        self._min_t: Optional[int] = None
        self._max_t: Optional[int] = None
        self._pending = 0
        self.flushes = 0
        self.closed = False
        # write failure (see the module doc): the error, where the file was cut, what was lost
        self.error: Optional[OSError] = None
        self.lost_on_failure = 0
        self.finished_after_failure: Optional[bool] = None
        self._good_end = self._file.tell()
        self._committed: Dict[str, int] = {}
        self._committed_t: tuple = (None, None)

    # -- topics ---------------------------------------------------------------------------------
    def add_topic(
        self,
        topic: str,
        type_name: str,
        qos_profiles: Optional[Iterable] = None,
        type_hash: Optional[str] = None,
        msgdef: Optional[str] = None,
        schema_encoding: str = SCHEMA_ENCODING,
    ) -> str:
        """Register a topic (idempotent for the same type).  ``qos_profiles``: rclpy QoSProfiles
        or v9 mappings (the offers of the recorded publishers); the default is the project's data
        QoS (``qos.data_profile()``).  ``msgdef``: the schema text when it is known (e.g. copied
        from another bag), else built from the ament index."""
        type_name = schema.canonical(type_name)
        if topic in self._topics:
            if self._topics[topic].type != type_name:
                raise ValueError(f'topic {topic} already has type {self._topics[topic].type}')
            return topic
        self._check_failed()
        from mcap.records import Channel, Schema

        if type_name not in self._schemas:
            text = msgdef if msgdef is not None else schema.full_text(type_name)
            try:  # schemas and channels go into the open chunk, which may be written now
                sid = self._mcap.register_schema(
                    name=type_name, encoding=schema_encoding, data=text.encode('utf-8')
                )
            except OSError as exc:
                self._fail(exc)
            self._schemas[type_name] = sid
            self._schema_records.append(
                Schema(
                    id=self._schemas[type_name],
                    name=type_name,
                    encoding=schema_encoding,
                    data=text.encode('utf-8'),
                )
            )
        profiles = [
            p if isinstance(p, dict) else qosmod.profile_to_dict(p)
            for p in (qos_profiles if qos_profiles is not None else [qosmod.data_profile()])
        ]
        th = type_hash if type_hash is not None else schema.type_hash(type_name)
        chan_meta = {'offered_qos_profiles': qosmod.dump_string(profiles), 'topic_type_hash': th}
        try:
            cid = self._mcap.register_channel(
                topic=topic,
                message_encoding=MESSAGE_ENCODING,
                schema_id=self._schemas[type_name],
                metadata=chan_meta,
            )
        except OSError as exc:
            self._fail(exc)
        if self._file.tell() != self._good_end:
            self._commit()
        self._channel_records.append(
            Channel(
                id=cid,
                topic=topic,
                message_encoding=MESSAGE_ENCODING,
                metadata=chan_meta,
                schema_id=self._schemas[type_name],
            )
        )
        header = (
            schema.has_header(type_name)
            if msgdef is None
            else (schema.has_header(type_name) or _msgdef_starts_with_header(msgdef))
        )
        self._topics[topic] = _Topic(topic, type_name, cid, profiles, th, header)
        return topic

    @property
    def topics(self) -> Dict[str, str]:
        return {t.name: t.type for t in self._topics.values()}

    def counts(self) -> Dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    # -- data -----------------------------------------------------------------------------------
    def write(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: Optional[int] = None,
        sequence: Optional[int] = None,
    ) -> None:
        """Write one serialized (CDR) message.  BagWriteError when the file cannot be written
        (this message and the open chunk's are lost; the writer has stopped)."""
        t = self._topics.get(topic)
        if t is None:
            raise KeyError(f'topic {topic!r} was not added')
        self._check_failed()
        if publish_time_ns is None:
            publish_time_ns = header_stamp_ns(data) if t.header else None
            if publish_time_ns is None or publish_time_ns < 0:
                publish_time_ns = log_time_ns
        t.sequence += 1
        t.count += 1
        self._pending += 1
        if self._min_t is None or log_time_ns < self._min_t:
            self._min_t = int(log_time_ns)
        if self._max_t is None or log_time_ns > self._max_t:
            self._max_t = int(log_time_ns)
        try:
            self._mcap.add_message(
                channel_id=t.channel_id,
                log_time=int(log_time_ns),
                data=bytes(data),
                publish_time=int(publish_time_ns),
                sequence=t.sequence if sequence is None else int(sequence) & 0xFFFFFFFF,
            )
        except OSError as exc:
            self._fail(exc)
        if self._file.tell() != self._good_end:
            self._commit()  # a chunk (with this message) went to the file

    def write_msg(self, topic: str, msg, log_time_ns: Optional[int] = None) -> None:
        """Serialize and write a message object; ``log_time_ns`` defaults to its header stamp
        (else the wall clock)."""
        from rclpy.serialization import serialize_message

        if topic not in self._topics:
            self.add_topic(topic, schema.type_name_of(msg))
        data = serialize_message(msg)
        if log_time_ns is None:
            st = header_stamp_ns(data) if self._topics[topic].header else None
            log_time_ns = st if st is not None else time.time_ns()
        self.write(topic, data, log_time_ns)

    def flush(self) -> bool:
        """Close the open chunk and hand it to the OS; True when something was written."""
        if self.closed or self._pending == 0:
            return False
        self._check_failed()
        try:
            self._mcap.flush()
        except OSError as exc:
            self._fail(exc)
        self._commit()
        self._pending = 0
        self.flushes += 1
        return True

    # -- write failure ----------------------------------------------------------------------
    def _commit(self) -> None:
        """Everything written so far is in complete records on the file."""
        self._good_end = self._file.tell()
        self._committed = {name: t.count for name, t in self._topics.items()}
        self._committed_t = (self._min_t, self._max_t)

    def _check_failed(self) -> None:
        if self.error is not None:
            raise BagWriteError(
                self.error.errno, f'{self.file_path}: writing stopped earlier: {self.error}'
            )

    def _fail(self, exc: OSError) -> None:
        """Stop writing: cut the file back to the last complete record, forget what was not
        written, raise BagWriteError."""
        self.error = exc
        self.lost_on_failure = self.message_count - sum(self._committed.values())
        for name, t in self._topics.items():
            t.count = self._committed.get(name, 0)
        self._min_t, self._max_t = self._committed_t
        self._pending = 0
        try:
            self._file.truncate(self._good_end)
        except OSError:
            pass
        raise BagWriteError(
            exc.errno,
            f'{self.file_path}: {exc.strerror or exc}; writing stopped, the file keeps the '
            f'{self.message_count} messages of the complete chunks before',
        ) from exc

    def _finish_after_failure(self) -> None:
        """Summary and footer in place after the last complete chunk, metadata.yaml with what
        the file holds (see the module doc).  When they do not fit (the space freed by cutting
        off the failed chunk was taken, a file size limit), the fewest last chunks that free
        the room they need are given up, once; if that does not do either, the file is left cut
        at a record boundary (readable front to back: bev bag repair)."""
        from bev_energy_model.bag import truncated

        fd = self._file.fd
        end = self._good_end
        self.finished_after_failure = False
        try:
            for attempt in range(2):
                try:
                    data = truncated.scan(fd, end)
                except (OSError, truncated.TruncatedFileError):
                    break
                self._count_from(data)
                meta = self.metadata()
                text = _dump(meta)
                records = truncated.tail(
                    end,
                    data,
                    self._schema_records,
                    self._channel_records,
                    [('rosbag2', {'serialized_metadata': text})],
                )
                try:
                    truncated.finish(fd, end, records)
                    write_metadata_yaml(self._dir, meta)
                    self.finished_after_failure = True
                    return
                except OSError:
                    os.ftruncate(fd, end)
                    if attempt or not data.chunk_indexes:
                        break
                    need = len(records) + len(text) + 1024  # + metadata.yaml
                    for ci in reversed(data.chunk_indexes):
                        end = ci.chunk_start_offset
                        if self._good_end - end >= need:
                            break
                    os.ftruncate(fd, end)
            self._count_from(truncated.scan(fd, end))
        except (OSError, truncated.TruncatedFileError):
            pass
        finally:
            self._good_end = end
            self._file.close()

    def _count_from(self, data) -> None:
        """Counts and time range = what the data section ``data`` (a scan) holds."""
        for t in self._topics.values():
            n = data.counts.get(t.channel_id, 0)
            self.lost_on_failure += t.count - n
            t.count = n
        if data.message_count:
            self._min_t, self._max_t = data.start_ns, data.end_ns
        else:
            self._min_t = self._max_t = None

    # -- closing --------------------------------------------------------------------------------
    def metadata(self) -> Dict[str, Any]:
        """The rosbag2_bagfile_information mapping (metadata version 9)."""
        start = self._min_t if self._min_t is not None else 0
        duration = (self._max_t - self._min_t) if self._min_t is not None else 0
        count = self.message_count
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.type,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': t.qos_profiles,
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.count,
                }
                for t in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [
                {
                    'path': self.file_name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': count,
                }
            ],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes, footer) and write metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        if self.error is None:
            meta = self.metadata()
            try:
                self._mcap.add_metadata('rosbag2', {'serialized_metadata': _dump(meta)})
                self._mcap.finish()
            except OSError as exc:  # no room for the last chunk or the summary
                try:
                    self._fail(exc)
                except BagWriteError:
                    pass
            else:
                self._file.close()
                write_metadata_yaml(self._dir, meta)
                if self._dir != self.path:  # replacing a bag: move the finished one in
                    self._output.commit([self.file_name, 'metadata.yaml'])
                    self._dir = self.path
                    self.file_path = self.path / self.file_name
                return
        # A failed write: finished in place where it was written.  When it was replacing a bag,
        # the incomplete new one is not moved over the complete old one: it stays in the
        # staging folder (file_path says where) and the old bag is kept as it was.
        self._finish_after_failure()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _msgdef_starts_with_header(text: str) -> bool:
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line:
            continue
        return line.split()[0] in ('std_msgs/Header', 'Header', 'std_msgs/msg/Header')
    return False


class _Dumper(yaml.SafeDumper):
    """Block style with indented sequences, as yaml-cpp (rosbag2) writes them."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


def _dump(meta: Dict[str, Any]) -> str:
    return yaml.dump(meta, Dumper=_Dumper, default_flow_style=False, sort_keys=False)


def write_metadata_yaml(folder: Path, meta: Dict[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically (temp file + rename)."""
    path = Path(folder) / 'metadata.yaml'
    tmp = path.with_suffix('.yaml.tmp')
    try:
        tmp.write_text(_dump({'rosbag2_bagfile_information': meta}), encoding='utf-8')
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # no half-written metadata (e.g. the disk is full)
        raise
    return path
