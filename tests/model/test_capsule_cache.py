"""The capsule cache (``coavoid.model.geometry.capsule_cache``) and the cache folder
(``coavoid.model.cache``): a hit gives the fitted capsules to the last bit, a corrupt entry
is refitted and rewritten, a changed URDF misses, ``COAVOID_CACHE_DIR`` is honoured."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coavoid.model import cache
from coavoid.model.arms.urdf import UrdfArm
from coavoid.model.geometry import capsule_cache
from coavoid.scenarios.build import arm_capsules

URDF = """<robot name="tiny">
  <link name="base"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="upper"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.2"/><geometry><box size="0.05 0.06 {length}"/></geometry>
    </collision></link>
  <link name="fore"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.15" rpy="0.1 0 0"/><geometry><box size="0.04 0.05 0.3"/>
    </geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
</robot>
"""


def _arm(tmp_path: Path, length: float = 0.4) -> UrdfArm:
    path = tmp_path / "tiny.urdf"
    path.write_text(URDF.format(length=length))
    return UrdfArm(source=str(path), name="tiny")


def _entries(folder: Path) -> list[Path]:
    return sorted((folder / capsule_cache.KIND).glob("*.json"))


@pytest.fixture
def cache_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv(cache.ENV, str(folder))
    return folder


def _same(caps_a: list, caps_b: list) -> None:
    assert [(c.body, c.a, c.b, c.radius, c.name) for c in caps_a] == \
        [(c.body, c.a, c.b, c.radius, c.name) for c in caps_b]


def _body_vertices(arm: UrdfArm) -> dict[int, np.ndarray]:
    from coavoid.scenarios.build import _body_vertices as bv

    return bv(arm)


def test_hit_gives_the_fitted_capsules_exactly(cache_folder: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    arm = _arm(tmp_path)
    bodies = _body_vertices(arm)
    fresh = capsule_cache.fit_capsules(bodies, use_cache=False)
    assert _entries(cache_folder) == []
    fitted = arm_capsules(arm)  # a miss: fits and writes the entry
    assert len(_entries(cache_folder)) == 1
    from coavoid.model.geometry import capsules

    def no_fit(*_args: object) -> None:
        raise AssertionError("a cache hit must not fit")

    monkeypatch.setattr(capsules, "fit_capsule", no_fit)
    _same(arm_capsules(arm), fitted)
    hit = capsule_cache.fit_capsules(bodies)
    assert sorted(hit) == sorted(fresh) == [1, 2]
    for body, (a, b, r) in fresh.items():  # to the last bit
        assert np.array_equal(hit[body][0], a) and np.array_equal(hit[body][1], b)
        assert hit[body][2] == r


@pytest.mark.parametrize("damage", ["", "{not json", '{"capsules": [[1, [0, 0], [0, 0, 0], 1]]}',
                                    '{"capsules": [[1, [0, 0, 0], [0, 0, 0], -1]]}',
                                    '{"capsules": []}', "\xff\xfe"])
def test_corrupt_entry_is_refitted(cache_folder: Path, tmp_path: Path, damage: str) -> None:
    arm = _arm(tmp_path)
    fitted = arm_capsules(arm)
    (entry,) = _entries(cache_folder)
    entry.write_bytes(damage.encode("latin-1"))
    _same(arm_capsules(arm), fitted)
    assert json.loads(entry.read_text())["capsules"]  # rewritten whole


def test_changed_urdf_misses(cache_folder: Path, tmp_path: Path) -> None:
    short = arm_capsules(_arm(tmp_path, 0.4))
    longer = arm_capsules(_arm(tmp_path, 0.5))  # same file name, other geometry
    assert len(_entries(cache_folder)) == 2
    assert short[0].b != longer[0].b or short[0].radius != longer[0].radius


def test_cache_folder_layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(cache.ENV, str(tmp_path / "c"))
    assert cache.cache_dir("capsules") == tmp_path / "c" / "capsules"
    from coavoid.control.mpc import blocks

    assert blocks.cache_dir() == tmp_path / "c" / "casadi"
    monkeypatch.setenv(cache.ENV, "")
    assert cache.cache_root() == Path.home() / ".cache" / "coavoid"
    with pytest.raises(ValueError, match="plain folder name"):
        cache.cache_dir("../x")
    with pytest.raises(ValueError, match="plain file name"):
        cache.read_entry("capsules", "../x")


def test_unwritable_cache_is_skipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(cache.ENV, str(blocker))
    assert cache.write_entry("capsules", "k", {"x": 1}) is None
    assert cache.read_entry("capsules", "k") is None
    assert len(arm_capsules(_arm(tmp_path))) == 2  # fitted all the same
