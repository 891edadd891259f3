import json

from hybridplan.data.cache import SceneCache, assign_splits, build_cache
from hybridplan.data.commonroad import map_name_of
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
