import csv
import json
from collections import Counter

import pytest

from hybridplan.data.cache import SceneCache, assign_splits, build_cache
from hybridplan.data.record import map_name_of
from hybridplan.data.config import DataConfig

FILES = ["USA_US101-10_1_T-1.xml", "USA_US101-15_1_T-1.xml", "USA_US101-22_1_T-1.xml", "USA_US101-3_1_T-1.xml",
         "USA_US101-3_2_T-1.xml", "DEU_Muc-1_1_T-1.xml", "DEU_Muc-2_1_T-1.xml"]


def test_map_names():
    assert map_name_of("USA_US101-10_1_T-1") == "USA_US101-10"
    assert map_name_of("DEU_Hhr-1_1") == "DEU_Hhr-1"
    assert map_name_of("USA_US101-1_1_S-1") == "USA_US101-1"


def test_assign_splits_is_disjoint_balanced_and_deterministic():
    counts = {f"FAM-{i}": 100 + 7 * i for i in range(20)}
    counts.update({"TWO-1": 50, "TWO-2": 10, "ONE-1": 5})
    a = assign_splits(counts, DataConfig())
    assert a == assign_splits(dict(reversed(list(counts.items()))), DataConfig())
    names = a["train"] + a["val"] + a["test"]
    assert sorted(names) == sorted(counts) and len(set(names)) == len(names)
    fam_total = sum(v for k, v in counts.items() if k.startswith("FAM"))
    share = {s: sum(counts[m] for m in a[s] if m.startswith("FAM")) / fam_total for s in a}
    assert abs(share["train"] - 0.7) < 0.05 and abs(share["test"] - 0.15) < 0.05
    assert "TWO-1" in a["train"] and "TWO-2" in a["test"] and "ONE-1" in a["train"]


def test_build_cache_on_real_files(tmp_path, data_dir):
    src = tmp_path / "src"
    src.mkdir()
    for name in FILES:
        (src / name).symlink_to(data_dir / name)
    summary = build_cache(src, tmp_path / "cache", workers=2, progress=False)
    on_disk = json.loads((tmp_path / "cache" / "summary.json").read_text())
    assert on_disk["samples"] == summary["samples"] > 0
    splits = on_disk["splits"]
    sets = [set(splits[s]) for s in ("train", "val", "test")]
    assert not (sets[0] & sets[1] or sets[0] & sets[2] or sets[1] & sets[2])
    cache = SceneCache(tmp_path / "cache")
    assert len(cache.split("all")) == summary["samples"]
    for row in cache.split("all")[:: max(1, summary["samples"] // 5)]:
        scene = cache.scene(row)
        assert row.map_name in splits[row.split]
        assert scene.scene_id == f"{row.stem}:{row.ego_id}:{row.t0_step}"
        prev = cache.previous(scene)
        assert prev is not None and prev.t0_step == row.t0_step - 5


SIND_WINDOWS = ["CHN_SIND-8021_75_T-150.cr.xml", "CHN_SIND-8021_150_T-225.cr.xml", "CHN_SIND-852_1_T-75.cr.xml",
                "CHN_SIND-852_75_T-150.cr.xml", "CHN_SIND-861_1_T-75.cr.xml", "CHN_SIND-861_75_T-150.cr.xml"]
CR_FILES = ["USA_US101-10_1_T-1.xml", "USA_US101-22_1_T-1.xml", "USA_US101-3_1_T-1.xml", "DEU_Muc-3_1_T-1.xml"]


def _folder(root, source, names):
    root.mkdir()
    for name in names:
        (root / name).symlink_to(source / name)
    return root


@pytest.fixture(scope="module")
def mixed_cache(tmp_path_factory, data_dir):
    sind = data_dir.parent / "sind"
    if not (sind / SIND_WINDOWS[0]).is_file():
        pytest.skip(f"SinD folder {sind} not found")
    tmp = tmp_path_factory.mktemp("mixed")
    cr = _folder(tmp / "cr", data_dir, CR_FILES)
    sd = _folder(tmp / "sind", sind, SIND_WINDOWS)
    summary = build_cache([cr, sd], tmp / "cache", workers=2, progress=False)
    return tmp / "cache", summary


def test_multi_source_build_counts_families(mixed_cache):
    root, summary = mixed_cache
    rows = list(csv.DictReader(open(root / "samples.csv")))
    assert summary["samples"] == len(rows) and summary["report"]["files_read"] == 10
    assert summary["report"]["records"] == 4 + 3 and summary["report"]["windows_joined"] == 6
    families = {r["family"] for r in rows}
    assert families == {"ngsim_highway", "sind"}
    for family, counts in summary["samples_per_family"].items():
        assert counts["all"] == sum(r["family"] == family for r in rows)
        assert sum(counts[s] for s in ("train", "val", "test")) == counts["all"]
    lights = summary["red_or_yellow_ahead_per_family"]
    assert lights["sind"]["all"] == sum(r["red_or_yellow_ahead"] == "1" for r in rows) > 0
    assert {r["family"] for r in rows if r["red_or_yellow_ahead"] == "1"} == {"sind"}


def test_sind_splits_are_recording_disjoint(mixed_cache):
    root, summary = mixed_cache
    rows = [r for r in SceneCache(root).rows if r.family == "sind"]
    split_of: dict[str, set] = {}
    for r in rows:
        assert r.map_name == r.stem.split("_")[0] + "_" + r.stem.split("_")[1]  # CHN_SIND-<recording>
        split_of.setdefault(r.map_name, set()).add(r.split)
    assert sorted(split_of) == ["CHN_SIND-8021", "CHN_SIND-852", "CHN_SIND-861"]
    assert all(len(s) == 1 for s in split_of.values())
    assert {next(iter(s)) for s in split_of.values()} == {"train", "val", "test"}
    # adding SinD leaves the CommonRoad maps where the same maps alone go
    rows_per_map = Counter(r.map_name for r in SceneCache(root).rows)
    maps = [m for split in summary["splits"].values() for m in split if not m.startswith("CHN_SIND")]
    alone = assign_splits({m: rows_per_map[m] for m in maps}, DataConfig())
    for split in ("train", "val", "test"):
        assert [m for m in summary["splits"][split] if not m.startswith("CHN_SIND")] == alone[split]


def test_joined_sind_scenes_come_back_from_the_cache(mixed_cache):
    root, _ = mixed_cache
    cache = SceneCache(root)
    row = next(r for r in cache.rows if r.stem == "CHN_SIND-8021_75_T-225" and r.t0_step > 400)
    scene = cache.scene(row)
    assert len(scene.map.traffic_lights) and scene.truth.light_states.shape[1] == 41
    prev = cache.previous(scene)
    assert prev is not None and prev.t0_step == row.t0_step - 5


def test_old_caches_ask_for_a_rebuild(mixed_cache, tmp_path):
    import pickle
    import shutil

    from hybridplan.data import DataError

    root, _ = mixed_cache
    old = tmp_path / "old"
    shutil.copytree(root, old)
    summary = json.loads((old / "summary.json").read_text())
    (old / "summary.json").write_text(json.dumps({**summary, "version": 1}))
    with pytest.raises(DataError, match="cache version 1.*rebuild"):
        SceneCache(old)
    (old / "summary.json").write_text(json.dumps(summary))
    cache = SceneCache(old)
    stem = cache.rows[0].stem
    # a record pickled when its class lived elsewhere (the 2018b-only loader's commonroad.Track)
    (old / "records" / f"{stem}.pkl").write_bytes(b"chybridplan.data.commonroad\nTrack\n.")
    with pytest.raises(DataError, match=f"{stem}.pkl.*rebuild"):
        cache.scene(cache.rows[0])
    record = pickle.loads((root / "records" / f"{cache.rows[-1].stem}.pkl").read_bytes())
    del record.__dict__["version"]
    (old / "records" / f"{cache.rows[-1].stem}.pkl").write_bytes(pickle.dumps(record))
    with pytest.raises(DataError, match="rebuild"):
        cache.scene(cache.rows[-1])


def test_data_build_on_a_missing_folder_fails_in_one_line(tmp_path, capsys):
    from hybridplan.cli import main

    assert main(["data", "build", "--source", str(tmp_path / "nope"), "--out", str(tmp_path / "c"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope: no such file or folder" in err
    assert not (tmp_path / "c" / "summary.json").exists()
