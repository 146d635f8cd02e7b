"""SourceCheck (nodes/common.py), the per-message cross-talk rule, on its own: a message is ours
when its DDS writer sample number is above the last one taken and at most what our publisher
has sent; anything else is another process's and never reaches the callback."""

import pytest

from bev_energy_model.nodes.common import SourceCheck


class _Log:
    def __init__(self):
        self.errors = []

    def error(self, text, **_kw):
        self.errors.append(text)


class _Node:
    def __init__(self):
        self.log = _Log()

    def get_logger(self):
        return self.log


class _Pub:
    sent = 0


def _check(latched=False):
    got = []
    chk = SourceCheck(_Node(), got.append, latched)
    chk.topic = '/drive_sample'
    chk.pub = _Pub()
    return chk, got


def _deliver(chk, n, msg=None):
    chk(msg if msg is not None else f'#{n}', {'publication_sequence_number': n})


def test_our_stream_passes_in_order():
    chk, got = _check()
    chk.pub.sent = 3
    for n in (1, 2, 3):
        _deliver(chk, n)
    assert got == ['#1', '#2', '#3'] and chk.foreign == 0 and chk.gaps == 0


@pytest.mark.parametrize(
    'foreign, why',
    [
        (2, 'a younger stream: at or below the last taken'),
        (1, 'a younger stream from its start'),
        (500, 'an older stream: beyond what ours sent'),
    ],
)
def test_another_writers_samples_are_dropped(foreign, why):
    chk, got = _check()
    chk.pub.sent = 5
    for n in (1, 2, 3):
        _deliver(chk, n)
    _deliver(chk, foreign, msg='stranger')
    _deliver(chk, 4)
    assert 'stranger' not in got, why
    assert got == ['#1', '#2', '#3', '#4'] and chk.foreign == 1
    assert len(chk.node.log.errors) == 1 and 'did not publish' in chk.node.log.errors[0]


def test_before_our_publisher_sent_anything_every_message_is_foreign():
    chk, got = _check()
    _deliver(chk, 1, msg='stranger')  # ours has sent nothing yet
    assert got == [] and chk.foreign == 1


def test_a_gap_in_our_stream_is_counted_not_dropped():
    chk, got = _check()
    chk.pub.sent = 4
    _deliver(chk, 1)
    _deliver(chk, 4)
    assert got == ['#1', '#4'] and chk.gaps == 1 and chk.foreign == 0


def test_latched_topics_start_anywhere_and_unwired_checks_take_everything():
    chk, got = _check(latched=True)
    chk.pub.sent = 7
    _deliver(chk, 7)  # a late subscriber of a latched topic gets only the last sample
    assert got == ['#7'] and chk.gaps == 0
    open_chk, open_got = _check()
    open_chk.pub = None  # a node on its own: any publisher
    _deliver(open_chk, 99)
    open_chk('no info', {})
    assert open_got == ['#99', 'no info'] and open_chk.foreign == 0
