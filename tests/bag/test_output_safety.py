"""Output safety of every command that writes (bag.paths): only files a bag of ours owns are
replaced, an output is never (in, around or equal to) an input, foreign folders are refused,
impossible outputs fail before any work, and an interrupted overwrite leaves the old bag whole.

Every refusal is checked for what it must not do: the files are compared byte for byte before
and after."""

import hashlib
import json
import os
from pathlib import Path
import time

import pytest
from rclpy.serialization import serialize_message
import yaml

from bev_energy_model.bag import BagError, BagReader, BagWriter
from bev_energy_model.bag.paths import OutputError, check_bag_output
from bev_energy_model.cli import main as bev
from bev_msgs.msg import DriveSample


def _bag(path, n=50, t0=0):
    with BagWriter(path, chunk_size=2048) as w:
        w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        for i in range(n):
            m = DriveSample(sequence=i, speed_mps=float(i))
            m.header.stamp.sec = t0 + i
            w.write('/drive_sample', serialize_message(m), (t0 + i) * 10**9)
    return Path(path)


def _tree(root):
    """{relative path: sha256} of every file under root (symlinks by their target)."""
    out = {}
    for dirpath, _dirs, files in os.walk(root):
        for f in files:
            p = Path(dirpath) / f
            key = str(p.relative_to(root))
            out[key] = (
                'link:' + os.readlink(p)
                if p.is_symlink()
                else hashlib.sha256(p.read_bytes()).hexdigest()
            )
    return out


def _speeds(bag):
    with BagReader(bag) as r:
        return [m.msg.speed_mps for m in r.messages(deserialize=True)]


@pytest.fixture
def bags(tmp_path):
    """bags/run1 (a bag), bags/good (another), bags/README."""
    root = tmp_path / 'bags'
    _bag(root / 'run1')
    _bag(root / 'good', n=20)
    (root / 'README').write_text('precious notes\n')
    return root


def _cli(argv, capsys):
    rc = bev([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# -- issue 18 item 1, first case, and its neighbours --------------------------------------------
@pytest.mark.parametrize(
    'out, words',
    [
        ('.', 'contains the input'),  # the folder holding the bag
        ('run1', 'is the input'),
        ('run1/sub', 'lies inside the input'),
        ('good', None),  # another bag: replaced only with --overwrite... but never the source
        ('README', 'is an existing file'),
        ('..', 'contains the input'),
    ],
)
def test_repair_never_deletes_inputs_or_foreign_files(bags, capsys, monkeypatch, out, words):
    monkeypatch.chdir(bags)
    before = _tree(bags)
    rc, stdout, err = _cli(['bag', 'repair', 'run1', '--out', out, '--overwrite'], capsys)
    if words is None:  # a bag of ours: replaced by the repaired copy, nothing else touched
        assert rc == 0, err
        after = _tree(bags)
        assert {k: v for k, v in after.items() if not k.startswith('good/')} == {
            k: v for k, v in before.items() if not k.startswith('good/')
        }
        assert _speeds(bags / 'good') == [float(i) for i in range(50)]
        return
    assert rc == 2 and words in err and err.count('\n') == 1, err
    assert 'repaired bag' not in stdout
    assert _tree(bags) == before


def test_repair_through_symlink_and_relative_spelling(bags, capsys, tmp_path):
    (tmp_path / 'link').symlink_to(bags)
    before = _tree(bags)
    for out in (tmp_path / 'link', tmp_path / 'link' / 'run1', bags / 'good' / '..' / 'run1'):
        rc, _, err = _cli(['bag', 'repair', bags / 'run1', '--out', out, '--overwrite'], capsys)
        assert rc == 2 and ('is the input' in err or 'contains the input' in err), err
    assert _tree(bags) == before


def test_replay_refuses_the_folder_of_its_mcap_input(bags, capsys, tmp_path):
    """`bev replay b1/run_0.mcap --out b1 --overwrite` deleted the input: refused before any
    ROS start-up (exit 2, one line); also through a symlink and for a sub-folder."""
    before = _tree(bags)
    (tmp_path / 'alias').symlink_to(bags / 'run1')
    mcap = bags / 'run1' / 'run1_0.mcap'
    t0 = time.monotonic()
    for out in (bags / 'run1', tmp_path / 'alias', bags / 'run1' / 'new', bags):
        rc, _, err = _cli(['replay', mcap, '--out', out, '--overwrite'], capsys)
        assert rc == 2 and err.startswith('bev replay: error: --out') and err.count('\n') == 1
    assert time.monotonic() - t0 < 10
    assert _tree(bags) == before


# -- the writer: only what the old bag's metadata names ------------------------------------------
def test_overwrite_replaces_only_what_the_bag_owns(tmp_path):
    bag = _bag(tmp_path / 'b')
    (bag / 'my_vehicle.yaml').write_text('mass_kg: 1400\n')
    (bag / 'precious_0.mcap').write_bytes(b'not ours')
    (bag / 'README').write_text('notes\n')
    (bag / 'report').mkdir()
    (bag / 'report' / 'summary.json').write_text('{"figures": []}')
    (bag / 'summary.json').write_text(
        json.dumps({'samples_published': 50, 'parameters': {}, 'replay': False})
    )
    keep = {k: v for k, v in _tree(bag).items() if k not in ('b_0.mcap', 'metadata.yaml')}
    keep.pop('summary.json')  # a bev run summary of the old bag: the bag's own
    with BagWriter(bag, overwrite=True) as w:
        w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        m = DriveSample(sequence=0, speed_mps=42.0)
        w.write('/drive_sample', serialize_message(m), 5)
    after = _tree(bag)
    assert {k: after[k] for k in keep} == keep  # foreign files untouched, byte for byte
    assert 'summary.json' not in after  # the old run's summary went with its bag
    assert _speeds(bag) == [42.0]
    assert not [p for p in bag.iterdir() if p.name.startswith('new-bag.partial')]


def test_new_file_never_takes_the_name_of_a_foreign_file(tmp_path):
    bag = _bag(tmp_path / 'old')
    (bag / 'old_0.mcap').rename(bag / 'renamed_0.mcap')
    meta = (bag / 'metadata.yaml').read_text().replace('old_0.mcap', 'renamed_0.mcap')
    (bag / 'metadata.yaml').write_text(meta)
    target = tmp_path / 'precious'
    bag.rename(target)
    (target / 'precious_0.mcap').write_bytes(b'a file of the user with our naming scheme')
    with BagWriter(target, overwrite=True) as w:
        w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
        w.write('/drive_sample', serialize_message(DriveSample(speed_mps=3.0)), 1)
    assert (
        target / 'precious_0.mcap'
    ).read_bytes() == b'a file of the user with our naming scheme'
    assert not (target / 'renamed_0.mcap').exists()
    assert _speeds(target) == [3.0] and w.file_name == 'precious_0.1.mcap'


@pytest.mark.parametrize(
    'setup, words',
    [
        (lambda d: (d / 'my_vehicle.yaml').write_text('mass_kg: 1\n'), 'not a bag folder'),
        (lambda d: (d / 'x_0.mcap').write_bytes(b'\x89MCAP0\r\n'), 'unindexed bag'),
        (lambda d: (d / 'metadata.yaml').write_text('a: [1'), 'not replacing it'),
    ],
)
def test_overwrite_refuses_a_folder_that_is_not_a_bag(tmp_path, setup, words):
    d = tmp_path / 'd'
    d.mkdir()
    setup(d)
    before = _tree(d)
    with pytest.raises(OutputError, match=words):
        BagWriter(d, overwrite=True)
    assert _tree(d) == before


def test_empty_folder_and_no_overwrite(tmp_path):
    (tmp_path / 'empty').mkdir()
    _bag(tmp_path / 'empty')  # an empty folder holds nothing to lose
    with pytest.raises(OutputError, match='--overwrite replaces it'):
        BagWriter(tmp_path / 'empty')


@pytest.mark.parametrize(
    'names',
    [['../victim.mcap'], ['/abs/victim.mcap'], ['sub/victim.mcap'], ['link_0.mcap'], [7]],
)
def test_metadata_naming_a_file_outside_the_folder(tmp_path, names):
    """metadata.yaml may not name a file outside the bag folder: never read, never deleted."""
    victim = tmp_path / 'victim.mcap'
    _bag(tmp_path / 'src')
    victim.write_bytes((tmp_path / 'src' / 'src_0.mcap').read_bytes())
    bag = _bag(tmp_path / 'b')
    (bag / 'link_0.mcap').symlink_to(victim)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    info['relative_file_paths'] = names
    info['files'][0]['path'] = names[0]
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match='not a file|outside the bag folder'):
        BagReader(bag)
    with pytest.raises(OutputError, match='not replacing it'):
        BagWriter(bag, overwrite=True)
    with pytest.raises(BagError):
        from bev_energy_model.bag.repair import repair_bag

        repair_bag(bag, tmp_path / 'rep')
    assert victim.is_file() and (bag / 'link_0.mcap').is_symlink()


def test_metadata_alias_bomb_is_refused(tmp_path):
    bag = tmp_path / 'bomb'
    bag.mkdir()
    lines = ['a0: &a0 [x, x, x, x, x, x, x, x, x, x]']
    for i in range(1, 30):
        lines.append(f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 10) + ']')
    lines.append('rosbag2_bagfile_information: {relative_file_paths: [*a29]}')
    (bag / 'metadata.yaml').write_text('\n'.join(lines) + '\n')
    t0 = time.monotonic()
    with pytest.raises(BagError, match='alias'):
        BagReader(bag)
    assert time.monotonic() - t0 < 2


def test_several_mcaps_without_metadata_is_ambiguous(tmp_path):
    bag = _bag(tmp_path / 'b')
    (bag / 'metadata.yaml').unlink()
    (bag / 'precious_0.mcap').write_bytes((bag / 'b_0.mcap').read_bytes())
    with pytest.raises(BagError, match='name the file'):
        BagReader(bag)


# -- a crash in the middle of an overwrite --------------------------------------------------------
def test_interrupted_overwrite_leaves_the_old_bag_whole(tmp_path):
    """The new bag is staged inside the old folder until it is complete: a writer that dies
    (never closed) or raises leaves the old bag readable, message for message."""
    bag = _bag(tmp_path / 'b', n=50)
    before = _tree(bag)
    w = BagWriter(bag, overwrite=True, chunk_size=1024)
    w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
    for i in range(500):
        w.write('/drive_sample', serialize_message(DriveSample(speed_mps=-1.0)), i)
    w.flush()
    # the process "dies" here: nothing closes the writer
    after = _tree(bag)
    assert {k: v for k, v in after.items() if '/' not in k} == before
    assert _speeds(bag) == [float(i) for i in range(50)]
    staged = [p for p in bag.iterdir() if p.name.startswith('new-bag.partial')]
    assert len(staged) == 1 and (staged[0] / 'b_0.mcap').stat().st_size > 0
    w._file.close()


# -- impossible outputs fail at once --------------------------------------------------------------
@pytest.mark.parametrize('kind', ['under_file', 'proc', 'broken_link'])
@pytest.mark.parametrize(
    'cmd',
    [
        ['run', '--cycle', 'udds', '--no-record'],
        ['run', '--cycle', 'udds'],
        ['simulate', '--vehicle', 'bmw_i3_2014', '--cycle', 'udds'],
        ['bag', 'repair', 'BAG'],
        ['replay', 'BAG'],
        ['report', 'BAG', '--no-progress'],
    ],
)
def test_impossible_out_fails_before_any_work(tmp_path, capsys, kind, cmd):
    bag = _bag(tmp_path / 'in')
    f = tmp_path / 'a_file'
    f.write_text('x')
    out = {
        'under_file': f / 'x',
        'proc': Path('/proc/bev-no-such-dir/x'),
        'broken_link': tmp_path / 'dangling',
    }[kind]
    if kind == 'broken_link':
        out.symlink_to(tmp_path / 'nowhere' / 'deeper')
    argv = [str(bag) if a == 'BAG' else a for a in cmd] + ['--out', str(out)]
    t0 = time.monotonic()
    rc, _, err = _cli(argv, capsys)
    assert rc == 2 and err.count('\n') == 1 and 'Traceback' not in err, err
    assert time.monotonic() - t0 < 5  # no drive, no ROS start-up
    assert f.read_text() == 'x'


def test_import_tum_out_is_an_existing_file(tmp_path, capsys):
    f = tmp_path / 'existing.txt'
    f.write_text('keep me')
    trip = tmp_path / 'TripA99.csv'
    trip.write_text('Time [s];Velocity [km/h]\n0;0\n')
    rc, _, err = _cli(['import-tum', trip, '--out', f, '--overwrite'], capsys)
    assert rc == 2 and 'is an existing file, not a bag folder' in err
    assert 'use --overwrite' not in err and f.read_text() == 'keep me'
    rc, _, err = _cli(['import-tum', trip, '--out', tmp_path, '--overwrite'], capsys)
    assert rc == 2 and 'contains the input' in err
    rc, _, err = _cli(['import-tum', trip, '--out', trip, '--overwrite'], capsys)
    assert rc == 2 and 'is the input' in err and trip.read_text().startswith('Time')


def test_recorder_output_parameter_is_checked(tmp_path, ros_context):
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.common import StartupError
    from bev_energy_model.nodes.recorder_node import RecorderNode

    d = tmp_path / 'notes'
    d.mkdir()
    (d / 'todo.yaml').write_text('a: 1\n')
    with pytest.raises(StartupError, match='not a bag folder'):
        RecorderNode(
            'recorder',
            context=ros_context,
            parameter_overrides=[
                Parameter('output', value=str(d)),
                Parameter('overwrite', value=True),
            ],
        )
    assert (d / 'todo.yaml').read_text() == 'a: 1\n'


# -- run --no-record, simulate: files of their own ------------------------------------------------
def test_no_record_summary_never_replaces_a_bag_summary(bags, capsys):
    s = bags / 'run1' / 'summary.json'
    s.write_text(json.dumps({'samples_published': 1, 'parameters': {'x': 1}, 'replay': False}))
    before = _tree(bags)
    for extra in ([], ['--overwrite']):
        rc, _, err = _cli(
            ['run', '--cycle', 'udds', '--no-record', '--out', bags / 'run1', *extra], capsys
        )
        assert rc == 2 and 'is a bag folder' in err
    assert _tree(bags) == before


def test_simulate_output_rules(tmp_path, capsys):
    out = tmp_path / 'sim'
    argv = ['simulate', '--vehicle', 'bmw_i3_2014', '--cycle', 'udds', '--out', out]
    assert _cli(argv, capsys)[0] == 0
    assert _cli(argv, capsys)[0] == 0  # its own earlier output: replaced, as always
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'summary.json').write_text('{"mine": true}')
    rc, _, err = _cli(argv[:-1] + [foreign], capsys)
    assert rc == 2 and 'summary.json, which bev simulate did not write' in err
    assert (foreign / 'summary.json').read_text() == '{"mine": true}'
    bag = _bag(tmp_path / 'bag')
    rc, _, err = _cli(argv[:-1] + [bag], capsys)
    assert rc == 2 and 'is a bag folder' in err
    cyc = tmp_path / 'cyc'
    cyc.mkdir()
    (cyc / 'timeseries.csv').write_text('time_s,speed_mps\n0,0\n10,5\n')
    rc, _, err = _cli(
        ['simulate', '--vehicle', 'bmw_i3_2014', '--cycle', cyc / 'timeseries.csv', '--out', cyc],
        capsys,
    )
    assert rc == 2 and 'input' in err
    assert (cyc / 'timeseries.csv').read_text() == 'time_s,speed_mps\n0,0\n10,5\n'


def test_check_is_pure(tmp_path):
    """The check creates and deletes nothing (the probe file is gone)."""
    check_bag_output(tmp_path / 'new' / 'deeper', overwrite=False)
    assert not (tmp_path / 'new').exists() and list(tmp_path.iterdir()) == []


# -- bev report: never into the bag, distinct folders ---------------------------------------------
def _report(argv, capsys):
    pytest.importorskip('matplotlib')
    return _cli(['report', *argv, '--no-progress'], capsys)


def test_report_never_overwrites_the_runs_summary(tmp_path, capsys):
    bag = _bag(tmp_path / 'run1')
    run_summary = {'samples_published': 50, 'parameters': {'energy_model': {'soc0': 0.7}}}
    run_summary['replay'] = False
    (bag / 'summary.json').write_text(json.dumps(run_summary))
    before = _tree(bag)
    for out in (bag, bag / '..' / 'run1'):
        rc, _, err = _report([bag, '--out', out], capsys)
        assert rc == 2 and 'is the input' in err and 'run1/report' in err, err
    assert _tree(bag) == before
    rc, _, err = _report([bag, '--out', bag / 'report'], capsys)  # make demo's layout
    assert rc == 0, err
    assert json.loads((bag / 'summary.json').read_text()) == run_summary
    assert json.loads((bag / 'report' / 'summary.json').read_text())['figures']
    rc, _, err = _report([bag, '--out', bag / 'report'], capsys)  # its own report: replaced
    assert rc == 0, err
    other = _bag(tmp_path / 'other')
    rc, _, err = _report([bag, '--out', other], capsys)  # another bag's folder
    assert rc == 2 and 'is a bag folder' in err
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'summary.md').write_text('my notes')
    rc, _, err = _report([bag, '--out', foreign], capsys)
    assert rc == 2 and 'summary.md, which bev report did not write' in err
    assert (foreign / 'summary.md').read_text() == 'my notes'


def test_report_same_names_get_distinct_folders(tmp_path, capsys):
    paths = [
        _bag(tmp_path / 'x' / 'a', n=30),
        _bag(tmp_path / 'y' / 'a', n=40),
        _bag(tmp_path / 'z' / 'a_2', n=50),
        _bag(tmp_path / 'w' / 'A', n=60),
    ]
    out = tmp_path / 'M'
    rc, stdout, err = _report([*paths, '--out', out], capsys)
    assert rc == 0, err
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert folders == ['A_3', 'a', 'a_2', 'a_2_2']
    got = {
        f: json.loads((out / f / 'summary.json').read_text())['drive']['samples'] for f in folders
    }
    assert got == {'a': 30, 'a_2': 40, 'a_2_2': 50, 'A_3': 60}
    rows = json.loads((out / 'comparison.json').read_text())
    assert [r['bag'] for r in rows] == ['a', 'a_2', 'a_2_2', 'A_3']


def test_report_of_several_bags_never_into_them(bags, capsys):
    before = _tree(bags)
    rc, _, err = _report([bags / 'run1', bags / 'good', '--out', bags], capsys)
    assert rc == 2 and 'input' in err
    assert _tree(bags) == before


def test_repair_default_out_of_a_mcap_in_its_bag_folder(bags, capsys, monkeypatch):
    """`bev bag repair run1/run1_0.mcap` goes beside the bag folder (run1_repaired), never into
    it; also from inside the folder (`bev bag repair run1_0.mcap`)."""
    monkeypatch.chdir(bags)
    rc, out, err = _cli(['bag', 'repair', 'run1/run1_0.mcap'], capsys)
    assert rc == 0 and 'repaired bag: run1_repaired' in out, err
    monkeypatch.chdir(bags / 'good')
    rc, out, err = _cli(['bag', 'repair', 'good_0.mcap'], capsys)
    assert rc == 0 and out.strip().endswith(str(bags / 'good_repaired')), (out, err)
    assert _speeds(bags / 'good_repaired') == [float(i) for i in range(20)]
