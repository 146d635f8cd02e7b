"""load_vehicle parses a preset once per content: the same immutable VehicleParams comes back
while the files (the preset and its ``extends`` chain) are unchanged; a changed file is read
again (core/vehicle.py, "Parsed once per content")."""

import _helpers  # noqa: F401  (puts the package on sys.path)
import pytest

from bev_energy_model.core import PresetError, load_vehicle
from bev_energy_model.core import vehicle as vehmod


@pytest.fixture
def parses(monkeypatch):
    """The files the preset loader's YAML parser (core/safe_yaml.py) parsed (as a list of their
    first lines)."""
    seen = []
    real = vehmod.safe_yaml.parse

    def counting(text, *a, **kw):
        seen.append(text.splitlines()[0] if text else '')
        return real(text, *a, **kw)

    monkeypatch.setattr(vehmod.safe_yaml, 'parse', counting)
    monkeypatch.setattr(vehmod, '_cache', type(vehmod._cache)())  # start empty
    return seen


def test_same_object_and_one_parse_per_file(parses):
    a = load_vehicle('bmw_i3_2014_epa')
    assert len(parses) == 2  # the preset and the bmw_i3_2014 it extends
    for _ in range(6):
        assert load_vehicle('bmw_i3_2014_epa') is a
    assert load_vehicle(vehmod.PRESET_DIR / 'bmw_i3_2014_epa.yaml') is a  # name = its path
    assert len(parses) == 2
    base = load_vehicle('bmw_i3_2014')
    assert load_vehicle('bmw_i3_2014') is base and len(parses) == 3


def test_relative_spelling_keeps_its_source(tmp_path, monkeypatch, parses):
    f = _write(tmp_path / 'v.yaml', f'extends: {vehmod.PRESET_DIR / "bmw_i3_2014.yaml"}\n')
    a = load_vehicle(f)
    monkeypatch.chdir(tmp_path)
    b = load_vehicle('v.yaml')  # the same file by another name: its own entry, equal values
    assert a.source == str(f) and b.source == 'v.yaml' and a.mass_kg == b.mass_kg
    assert load_vehicle('v.yaml') is b and load_vehicle(f) is a and len(parses) == 4


def _write(path, text):
    path.write_text(text)
    return path


def test_changed_file_or_parent_is_read_again(tmp_path, parses):
    parent = _write(
        tmp_path / 'parent.yaml', f'extends: {vehmod.PRESET_DIR / "bmw_i3_2014.yaml"}\n'
    )
    child = _write(tmp_path / 'child.yaml', 'extends: parent.yaml\nmass_kg: 1500.0\n')
    a = load_vehicle(child)
    n = len(parses)
    assert a.mass_kg == 1500.0 and n == 3
    _write(child, 'extends: parent.yaml\nmass_kg: 1500.0\n')  # rewritten, same content
    assert load_vehicle(child) is a and len(parses) == n
    _write(child, 'extends: parent.yaml\nmass_kg: 1600.0\n')
    b = load_vehicle(child)
    assert b.mass_kg == 1600.0 and len(parses) == n + 3
    assert load_vehicle(child) is b
    # a change in the parent (same child) is seen too
    _write(parent, f'extends: {vehmod.PRESET_DIR / "bmw_i3_2014.yaml"}\naux_power_w: 900.0\n')
    c = load_vehicle(child)
    assert c.aux_power_w == 900.0 and c.mass_kg == 1600.0 and c is not b
    # a broken file raises (nothing stale is returned), and errors are not cached
    _write(parent, 'extends: [\n')
    with pytest.raises(PresetError, match='parent.yaml'):
        load_vehicle(child)
    parent.unlink()
    with pytest.raises(PresetError, match='not found'):
        load_vehicle(child)
    _write(parent, f'extends: {vehmod.PRESET_DIR / "bmw_i3_2014.yaml"}\naux_power_w: 900.0\n')
    assert load_vehicle(child) == c


def test_cache_is_bounded(tmp_path, monkeypatch, parses):
    monkeypatch.setattr(vehmod, '_CACHE_SIZE', 3)
    base = vehmod.PRESET_DIR / 'bmw_i3_2014.yaml'
    files = [
        _write(tmp_path / f'p{i}.yaml', f'extends: {base}\nmass_kg: {1000 + i}\n')
        for i in range(5)
    ]
    got = [load_vehicle(f) for f in files]
    assert len(vehmod._cache) == 3 and [g.mass_kg for g in got] == [1000.0 + i for i in range(5)]
    assert load_vehicle(files[-1]) is got[-1]  # the newest kept, the oldest dropped
    n = len(parses)
    assert load_vehicle(files[0]) is not got[0] and len(parses) == n + 2
