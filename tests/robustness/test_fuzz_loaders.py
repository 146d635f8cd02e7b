"""Files from outside are untrusted: the bag, cycle-CSV, TUM-CSV and preset loaders, fed random
bytes, truncations and mutations of real small files, raise only their documented error types
(BagError; CycleError / PresetError / ValueError subclasses) and never hang (deadline per
example)."""

import atexit
from pathlib import Path
import shutil
import tempfile

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest

from bev_energy_model.bag.reader import BagError, BagReader
from bev_energy_model.core.cycles import CycleError, load_cycle
from bev_energy_model.core.tum import load_tum_trip
from bev_energy_model.core.vehicle import PRESET_DIR, PresetError, load_vehicle

REPO = Path(__file__).resolve().parents[2]
SHARED_TUM = REPO.parent / 'shared' / 'data' / 'tum_i3' / 'TripA01.csv'

FUZZ = settings(
    max_examples=200,
    deadline=2000,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _cycle_bytes() -> bytes:
    lines = (REPO / 'data' / 'cycles' / 'udds.csv').read_bytes().splitlines(keepends=True)
    return b''.join(lines[:60])


def _tum_bytes() -> bytes:
    """A slice of a real TUM trip (header + 40 rows) when the shared data is there, else a
    synthetic slice with the same header layout."""
    if SHARED_TUM.is_file():
        with open(SHARED_TUM, 'rb') as fh:
            return b''.join(fh.readline() for _ in range(41))
    head = (
        'Time [s];Velocity [km/h];Elevation [m];Motor Torque [Nm];'
        'Longitudinal Acceleration [m/s^2];Battery Voltage [V];Battery Current [A];SoC [%]\n'
    )
    rows = ''.join(
        f'{0.1 * i:.1f};{0.5 * i:.2f};500.0;{10 + i};0.1;360.{i % 10};{-20 - i};85.0\n'
        for i in range(40)
    )
    return (head + rows).encode('iso-8859-1')


def _mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for pos, val, kind in edits:
        if not b:
            break
        i = pos % len(b)
        if kind == 0:
            b[i] = val
        elif kind == 1:
            del b[i : i + 1 + val % 64]
        else:
            b[i:i] = bytes([val]) * (1 + val % 8)
    return bytes(b)


def _variants(real: bytes):
    edits = st.lists(
        st.tuples(st.integers(0, 1 << 30), st.integers(0, 255), st.integers(0, 2)),
        min_size=1,
        max_size=12,
    )
    return st.one_of(
        st.binary(max_size=4096),
        st.integers(0, len(real)).map(lambda n: real[:n]),
        edits.map(lambda e: _mutate(real, e)),
        st.tuples(st.integers(0, len(real)), edits).map(lambda a: _mutate(real[: a[0]], a[1])),
    )


def _write(tmp: Path, name: str, data: bytes) -> Path:
    p = tmp / name
    p.write_bytes(data)
    return p


_TMP = Path(tempfile.mkdtemp(prefix='bev_fuzz_'))  # module level: hypothesis reuses it
atexit.register(shutil.rmtree, _TMP, True)  # (each run left one in /tmp: 81 here)


@FUZZ
@given(data=_variants(_cycle_bytes()))
def test_cycle_csv_loader(data):
    p = _write(_TMP, 'c.csv', data)
    try:
        c = load_cycle(p)
    except CycleError as exc:
        assert '\n' not in str(exc) and str(p) in str(exc)
        return
    assert len(c) >= 2


@FUZZ
@given(data=_variants(_tum_bytes()))
def test_tum_csv_loader(data):
    p = _write(_TMP, 'TripX.csv', data)
    try:
        load_tum_trip(p)
    except ValueError:  # documented: ValueError naming file:line
        pass


@FUZZ
@given(data=_variants((PRESET_DIR / 'bmw_i3_2014.yaml').read_bytes()))
def test_preset_yaml_loader(data):
    p = _write(_TMP, 'v.yaml', data)
    try:
        load_vehicle(p)
    except PresetError as exc:
        assert '\n' not in str(exc)


_BAG_CACHE = {}


def _real_bag_bytes(small_bag) -> bytes:
    if 'b' not in _BAG_CACHE:
        mcap = next(Path(small_bag).glob('*.mcap'))
        _BAG_CACHE['b'] = mcap.read_bytes()
    return _BAG_CACHE['b']


def _read_all(path):
    with BagReader(path) as rd:
        n = 0
        for _ in rd.messages():
            n += 1
        return n


@pytest.fixture(scope='module')
def bag_bytes(small_bag):
    return _real_bag_bytes(small_bag)


@pytest.mark.ros
def test_bag_loader(bag_bytes):
    """Random bytes, truncations and mutations of a real small bag (one .mcap file, read to the
    end): only BagError."""

    @FUZZ
    @given(data=_variants(bag_bytes))
    def run(data):
        p = _write(_TMP, 'fuzz.mcap', data)
        try:
            _read_all(p)
        except BagError as exc:
            assert '\n' not in str(exc)

    run()


@pytest.mark.ros
def test_bag_folder_with_garbage_metadata(small_bag, tmp_path):
    import shutil

    d = tmp_path / 'bag'
    shutil.copytree(small_bag, d)
    for text in ['{{{', '!!python/object/apply:os.system ["true"]', '- a\n- b\n', '\x00\xff']:
        (d / 'metadata.yaml').write_bytes(
            text.encode('utf-8', 'surrogateescape') if isinstance(text, str) else text
        )
        try:
            _read_all(d)
        except BagError:
            pass
