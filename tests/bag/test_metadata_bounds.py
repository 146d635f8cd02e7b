"""A bag's metadata.yaml is YAML from outside too (core/safe_yaml.py): an alias bomb is refused
before it is built (one BagError line), a FIFO named metadata.yaml is not opened (it would
block) (the neighbours of issue 18 item 13's preset bomb)."""

import os
import threading
import time
import tracemalloc

import pytest

from bev_energy_model.bag import BagError, BagReader, BagWriter
from bev_msgs.msg import DriveSample


def _bag(tmp_path):
    bag = tmp_path / 'b'
    with BagWriter(bag) as w:
        for k in range(5):
            w.write_msg('/drive_sample', DriveSample(sequence=k), 1_000_000_000 + k)
    return bag


def _read(bag):
    with BagReader(bag) as r:
        return sum(1 for _ in r.messages())


def test_metadata_alias_bomb(tmp_path):
    bag = _bag(tmp_path)
    assert _read(bag) == 5
    lines = ['a0: &a0 [' + ', '.join(['"lol"'] * 10) + ']']
    for i in range(1, 9):
        lines.append(f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 10) + ']')
    lines.append('rosbag2_bagfile_information: {version: 9, x: *a8}')
    (bag / 'metadata.yaml').write_text('\n'.join(lines) + '\n')
    tracemalloc.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(BagError) as ei:
            _read(bag)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(ei.value)
    assert time.monotonic() - t0 < 5.0 and peak < 50e6, peak
    assert 'expands to more than' in msg and 'lol' not in msg and '\n' not in msg, msg


def test_metadata_fifo_does_not_block(tmp_path):
    bag = _bag(tmp_path)
    (bag / 'metadata.yaml').unlink()
    os.mkfifo(bag / 'metadata.yaml')
    out = {}

    def read():
        try:
            _read(bag)
            out['ok'] = True
        except BagError as exc:
            out['err'] = str(exc)

    th = threading.Thread(target=read, daemon=True)
    th.start()
    th.join(10.0)
    assert not th.is_alive(), 'BagReader blocked on a FIFO named metadata.yaml'
    assert out.get('ok') or 'FIFO' in out.get('err', ''), out  # (read without it, or refused)
