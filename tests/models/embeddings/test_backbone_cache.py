"""Embedding cache on a tiny recording: features equal the backbone's, built once, resumed, checked."""

import json
import logging
import shutil
from collections import namedtuple

import numpy as np
import pytest
import torch

from lcla_data import schema
from lcla_data.dataset import DatasetError, open_dataset
from models.backbones import load_backbone, save_tiny_backbone
from models.embeddings import build as build_module
from models.embeddings import cache as cache_module
from models.embeddings.cache import CacheError, EmbeddingCache, dataset_prompts
from models.embeddings.cache_format import dataset_fingerprint

CAMERA = schema.image_key()


@pytest.fixture(scope="module")
def dataset_root(shared_dataset):
    """The session's tiny Room A recording (read-only)."""
    return shared_dataset


@pytest.fixture(scope="module")
def backbone(tmp_path_factory):
    return load_backbone(save_tiny_backbone(tmp_path_factory.mktemp("bb") / "siglip", "siglip"))


@pytest.fixture(scope="module")
def built(dataset_root, backbone, tmp_path_factory):
    directory = tmp_path_factory.mktemp("cache") / "ego"
    return EmbeddingCache.build_or_open(
        dataset_root, CAMERA, backbone, directory=directory, batch_size=16, progress=False
    )


class Spy:
    """Counts the frames / prompts a backbone method is called with, then calls it."""

    def __init__(self, monkeypatch, backbone, name, fail_on_call=None):
        self.calls, self.items, self.method, self.fail_on_call = 0, 0, getattr(backbone, name), fail_on_call
        monkeypatch.setattr(backbone, name, self)

    def __call__(self, batch):
        self.calls += 1
        if self.fail_on_call is not None and self.calls == self.fail_on_call:
            raise KeyboardInterrupt("interrupted by the test")
        self.items += len(batch)
        return self.method(batch)


def snapshot(directory):
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def copy_dataset(dataset_root, destination):
    """A writable copy of the tiny dataset whose content differs (a meta file gains a field)."""
    copy = shutil.copytree(dataset_root, destination)
    room = json.loads((copy / schema.ROOM_META).read_text())
    (copy / schema.ROOM_META).write_text(json.dumps({**room, "note": "changed by the test"}))
    return copy


def test_cached_rows_equal_the_backbone_on_lerobot_frames(built, dataset_root, backbone):
    dataset = open_dataset(dataset_root)
    assert built.cached and len(built) == dataset.meta.total_frames
    assert built.patches.dtype == np.float16 and built.patches.shape[1:] == (
        backbone.dims.num_patches,
        backbone.dims.image_dim,
    )
    indices = [0, 21, len(dataset) - 1]
    images = torch.stack([dataset[i][CAMERA] for i in indices])  # LeRobot's float CHW in [0, 1]
    expected_patches, expected_pooled = backbone.encode_images(images)
    patches, pooled = built.image_features(torch.tensor(indices))
    assert patches.dtype == torch.float32 and patches.shape == expected_patches.shape
    torch.testing.assert_close(patches, expected_patches, atol=2e-2, rtol=1e-2)
    torch.testing.assert_close(pooled, expected_pooled, atol=2e-2, rtol=1e-2)
    assert (patches[0] - patches[2]).abs().max() > 0.1  # frames differ, so the rows are the right ones
    reversed_patches, _ = built.image_features(torch.tensor(indices[::-1]))
    torch.testing.assert_close(reversed_patches, patches.flip(0))


def test_header_records_dataset_camera_and_backbone(built, dataset_root, backbone):
    header = json.loads((built.directory / "header.json").read_text())
    assert header["dataset"]["root"] == str(dataset_root.resolve())
    assert header["camera_key"] == CAMERA
    assert header["backbone"]["weights_hash"] == backbone.weights_hash()
    assert header["frames_done"] == header["dataset"]["total_frames"] == len(built)
    expected_bytes = len(built) * (backbone.dims.num_patches * backbone.dims.image_dim) * 2
    assert (built.directory / "patches.f16").stat().st_size == expected_bytes


def test_dataset_prompts_are_encoded_with_the_cache_and_each_new_prompt_once(
    built, dataset_root, backbone, monkeypatch
):
    spy = Spy(monkeypatch, backbone, "encode_text")
    tasks = dataset_prompts(dataset_root)
    text, pooled = built.text_features(tasks[:2])
    assert spy.calls == 0  # stored when the cache was built
    prompts = ["go to the purple lamp", tasks[0], "go to the purple lamp"]
    first = built.text_features(prompts)
    second = built.text_features(prompts)
    assert spy.items == 1  # one distinct new prompt, encoded once
    monkeypatch.undo()
    expected_text, expected_pooled = backbone.encode_text(prompts)
    torch.testing.assert_close(first[0], expected_text)
    torch.testing.assert_close(second[1], expected_pooled)
    torch.testing.assert_close(text, backbone.encode_text(tasks[:2])[0])


def test_reopening_a_complete_cache_encodes_nothing(built, dataset_root, backbone, monkeypatch):
    images, texts = Spy(monkeypatch, backbone, "encode_images"), Spy(monkeypatch, backbone, "encode_text")
    before = snapshot(built.directory)
    again = EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, directory=built.directory, progress=False)
    assert images.calls == 0 and texts.calls == 0
    np.testing.assert_array_equal(again.patches, built.patches)
    assert snapshot(built.directory) == before


def test_an_open_dataset_finds_the_same_cache(built, dataset_root, backbone, monkeypatch):
    spy = Spy(monkeypatch, backbone, "encode_images")
    again = EmbeddingCache.build_or_open(
        open_dataset(dataset_root), CAMERA, backbone, directory=built.directory, progress=False
    )
    assert spy.calls == 0 and len(again) == len(built)


def test_an_interrupted_build_resumes_where_it_stopped(built, dataset_root, backbone, monkeypatch, tmp_path):
    directory = tmp_path / "partial"
    Spy(monkeypatch, backbone, "encode_images", fail_on_call=3)
    with pytest.raises(KeyboardInterrupt):
        EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, directory=directory, batch_size=8, progress=False)
    assert json.loads((directory / "header.json").read_text())["frames_done"] == 16
    monkeypatch.undo()
    spy = Spy(monkeypatch, backbone, "encode_images")
    resumed = EmbeddingCache.build_or_open(
        dataset_root, CAMERA, backbone, directory=directory, batch_size=8, progress=False
    )
    assert spy.items == len(built) - 16
    np.testing.assert_allclose(resumed.patches, built.patches, atol=2e-3)
    np.testing.assert_allclose(resumed.pooled, built.pooled, atol=2e-3)


def test_two_builders_at_once_build_the_cache_once(built, dataset_root, backbone, monkeypatch, tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    spy = Spy(monkeypatch, backbone, "encode_images")
    directory = tmp_path / "shared"
    with ThreadPoolExecutor(2) as pool:  # flock excludes separate opens of the lock file, threads included
        caches = list(
            pool.map(
                lambda _: EmbeddingCache.build_or_open(
                    dataset_root, CAMERA, backbone, directory=directory, batch_size=16, progress=False
                ),
                range(2),
            )
        )
    assert spy.items == len(built)
    for cache in caches:
        np.testing.assert_allclose(cache.patches, built.patches, atol=2e-3)


def test_a_stale_cache_is_rebuilt(dataset_root, backbone, monkeypatch, tmp_path, caplog):
    root = shutil.copytree(dataset_root, tmp_path / "data")
    directory = tmp_path / "cache"
    EmbeddingCache.build_or_open(root, CAMERA, backbone, directory=directory, progress=False)
    copy_dataset(root, tmp_path / "changed")
    shutil.rmtree(root)
    (tmp_path / "changed").rename(root)  # the same root now holds different content
    spy = Spy(monkeypatch, backbone, "encode_images")
    with caplog.at_level(logging.WARNING, logger=cache_module.__name__):
        rebuilt = EmbeddingCache.build_or_open(root, CAMERA, backbone, directory=directory, progress=False)
    assert "stale embedding cache" in caplog.text
    assert spy.items == len(rebuilt)
    assert rebuilt.header["dataset"]["fingerprint"] == dataset_fingerprint(root)


def test_a_cache_of_another_dataset_is_refused_and_left_unchanged(built, dataset_root, backbone, tmp_path):
    other = copy_dataset(dataset_root, tmp_path / "other")
    before = snapshot(built.directory)
    with pytest.raises(CacheError) as err:
        EmbeddingCache.build_or_open(other, CAMERA, backbone, directory=built.directory, progress=False)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"{built.directory / 'header.json'}: built for dataset {dataset_root.resolve()}")
    assert f"expected {other.resolve()}" in message
    assert message.endswith("leave --cache_dir unset (one directory per dataset)")  # says what to do
    assert snapshot(built.directory) == before


def test_a_cache_of_another_backbone_is_refused_and_left_unchanged(built, dataset_root, tmp_path):
    other = load_backbone(save_tiny_backbone(tmp_path / "other", "siglip", seed=1))
    before = snapshot(built.directory)
    with pytest.raises(CacheError, match=r"header.json: built for backbone .* expected .*other"):
        EmbeddingCache.build_or_open(dataset_root, CAMERA, other, directory=built.directory, progress=False)
    assert snapshot(built.directory) == before


def test_a_truncated_cache_file_is_an_error_naming_it(built, dataset_root, backbone, tmp_path):
    directory = shutil.copytree(built.directory, tmp_path / "truncated")
    size = (directory / "pooled.f16").stat().st_size
    with (directory / "pooled.f16").open("r+b") as f:
        f.truncate(size - 10)
    before = snapshot(directory)
    with pytest.raises(CacheError) as err:
        EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, directory=directory, progress=False)
    assert str(err.value).startswith(f"{directory / 'pooled.f16'}: holds {size - 10} bytes, expected {size} bytes")
    assert "\n" not in str(err.value)
    assert snapshot(directory) == before


def test_a_corrupt_header_is_an_error_naming_it(dataset_root, backbone, tmp_path):
    (tmp_path / "header.json").write_text("{not json")
    with pytest.raises(CacheError, match=f"^{tmp_path / 'header.json'}: not valid JSON"):
        EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, directory=tmp_path, progress=False)


def test_size_is_logged_and_a_cache_too_big_computes_features_on_the_fly(dataset_root, backbone, tmp_path, caplog):
    directory = tmp_path / "small"
    with caplog.at_level(logging.INFO, logger=cache_module.__name__):
        cache = EmbeddingCache.build_or_open(
            dataset_root, CAMERA, backbone, directory=directory, max_bytes=1000, progress=False
        )
    assert "float16 = " in caplog.text and "computing features on the fly" in caplog.text
    assert not cache.cached and not (directory / "header.json").exists()
    images = torch.rand(2, 3, 64, 64)
    patches, pooled = cache.image_features(torch.tensor([0, 1]), images)
    torch.testing.assert_close(patches, backbone.encode_images(images)[0])
    with pytest.raises(CacheError, match="on the fly .* pass the batch's images"):
        cache.image_features(torch.tensor([0]))


def test_a_disk_without_room_falls_back_to_on_the_fly(dataset_root, backbone, tmp_path, monkeypatch, caplog):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**6, 10**6 - 100, 100))
    with caplog.at_level(logging.WARNING, logger=cache_module.__name__):
        cache = EmbeddingCache.build_or_open(
            dataset_root, CAMERA, backbone, directory=tmp_path / "full", progress=False
        )
    assert not cache.cached and "only 95 B may be used" in caplog.text


def test_the_default_directory_is_keyed_by_dataset_camera_and_backbone(
    built, dataset_root, backbone, tmp_path, monkeypatch
):
    monkeypatch.setenv("LCLA_CACHE", str(tmp_path))
    cache = EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, progress=False)
    relative = cache.directory.relative_to(tmp_path)
    assert relative.parts[0].startswith(f"{dataset_root.name}-") and relative.parts[1] == CAMERA
    assert relative.parts[2] == f"siglip-{backbone.fingerprint()[:16]}"
    np.testing.assert_array_equal(cache.patches, built.patches)


def test_a_cache_sent_to_a_worker_reopens_its_memmaps(built):
    state = built.__getstate__()  # what pickling for a DataLoader worker sends
    assert state["patches"] is None and state["pooled"] is None
    clone = EmbeddingCache.__new__(EmbeddingCache)
    clone.__setstate__(state)
    patches, pooled = clone.rows([5, 3])
    np.testing.assert_array_equal(patches, np.asarray(built.patches[[5, 3]]))
    np.testing.assert_array_equal(pooled, np.asarray(built.pooled[[5, 3]]))


def test_bad_arguments_are_one_line_errors(dataset_root, backbone, tmp_path):
    with pytest.raises(CacheError, match="batch_size: expected a positive integer, found 0"):
        EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, directory=tmp_path, batch_size=0)
    with pytest.raises(DatasetError, match=r"missing feature\(s\) \['observation.images.top'\]"):
        EmbeddingCache.build_or_open(dataset_root, "observation.images.top", backbone, directory=tmp_path)
    with pytest.raises(CacheError, match="text_features: expected at least one prompt"):
        EmbeddingCache(backbone).text_features([])


def test_out_of_range_index_is_an_error(built):
    with pytest.raises(CacheError, match=f"frame index {len(built)} out of range"):
        built.image_features(torch.tensor([0, len(built)]))


def test_text_features_of_other_text_preprocessing_are_encoded_again(
    built, dataset_root, backbone, tmp_path, monkeypatch
):
    from dataclasses import replace

    directory = shutil.copytree(built.directory, tmp_path / "copy")
    monkeypatch.setattr(backbone, "text", replace(backbone.text, lowercase=not backbone.text.lowercase))
    spy = Spy(monkeypatch, backbone, "encode_text")
    EmbeddingCache.build_or_open(dataset_root, CAMERA, backbone, directory=directory, progress=False)
    assert spy.items == len(dataset_prompts(dataset_root))  # stored under the old preprocessing: encoded again


VIEWS = [CAMERA, CAMERA + "_aug0", CAMERA + "_aug1"]


def _free(monkeypatch, free):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**12, 10**12 - free, free))


@pytest.mark.parametrize(
    "views_that_fit, choice, cached", [(3.2, "all", VIEWS), (1.5, "camera", [CAMERA]), (0.5, "on_the_fly", [])]
)
def test_plan_caches_takes_the_first_choice_that_fits_and_says_what_it_needs(
    backbone, tmp_path, monkeypatch, views_that_fit, choice, cached
):
    from models.embeddings.plan import DISK_HEADROOM, plan_caches, view_bytes

    per_view = view_bytes(100, backbone)
    _free(monkeypatch, int(views_that_fit * per_view / DISK_HEADROOM))
    plan = plan_caches(100, VIEWS, CAMERA, backbone, {v: tmp_path / v for v in VIEWS})
    assert (plan.choice, list(plan.cached)) == (choice, cached)
    assert list(plan.on_the_fly) == [v for v in VIEWS if v not in cached] and plan.needed == 3 * per_view
    dims = backbone.dims
    assert (
        f"3 view(s) x 100 frames x ({dims.num_patches} x {dims.image_dim} + {dims.embed_dim}) float16" in plan.summary
    )
    assert f"usable at {tmp_path}" in plan.summary and f"cache_views={choice} (auto" in plan.summary


def test_plan_caches_refuses_an_asked_for_choice_that_does_not_fit(backbone, tmp_path, monkeypatch):
    from models.embeddings.plan import plan_caches, view_bytes

    _free(monkeypatch, int(1.5 * view_bytes(100, backbone)))
    with pytest.raises(
        CacheError,
        match=r"^cache_views=all: embedding cache: 3 view\(s\).*does not fit; pass "
        r"--cache_views=camera",
    ):
        plan_caches(100, VIEWS, CAMERA, backbone, {v: tmp_path / v for v in VIEWS}, cache_views="all")


def test_plan_caches_counts_a_cache_already_on_disk_as_no_new_space(built, backbone, monkeypatch):
    from models.embeddings.plan import plan_caches

    _free(monkeypatch, 0)
    plan = plan_caches(len(built), [CAMERA], CAMERA, backbone, {CAMERA: built.directory})
    assert plan.choice == "all" and "0 B not yet on disk" in plan.summary


@pytest.fixture(scope="module")
def doubled(dataset_root, tmp_path_factory):
    """The tiny recording with its own episodes appended again (LeRobot's aggregation, as an on-policy round
    appends its visited episodes to the offline data): its first frames are ``dataset_root``'s."""
    from lcla_data.shards import merge_shards

    return merge_shards([dataset_root, dataset_root], tmp_path_factory.mktemp("doubled") / "ds", "lcla/doubled")


def test_a_prefix_cache_is_copied_and_only_the_appended_frames_are_encoded(
    built, doubled, backbone, monkeypatch, tmp_path
):
    spy = Spy(monkeypatch, backbone, "encode_images")
    seeded = EmbeddingCache.build_or_open(
        doubled, CAMERA, backbone, directory=tmp_path / "seeded", batch_size=16, prefix=built.directory, progress=False
    )
    assert spy.items == len(built) + 2  # the appended frames, and the first and last copied ones checked
    monkeypatch.undo()
    full = EmbeddingCache.build_or_open(
        doubled, CAMERA, backbone, directory=tmp_path / "full", batch_size=16, progress=False
    )
    assert len(seeded) == len(full) == 2 * len(built)
    np.testing.assert_allclose(seeded.patches, full.patches, atol=2e-3)
    np.testing.assert_allclose(seeded.pooled, full.pooled, atol=2e-3)
    np.testing.assert_array_equal(seeded.patches[: len(built)], built.patches)


def test_a_prefix_cache_whose_rows_differ_is_not_used(built, doubled, backbone, monkeypatch, tmp_path, caplog):
    wrong = shutil.copytree(built.directory, tmp_path / "wrong")
    patches = np.memmap(wrong / "patches.f16", dtype=np.float16, mode="r+", shape=built.patches.shape)
    patches[-1] += 1.0  # the last copied frame is not this dataset's
    patches.flush()
    del patches
    spy = Spy(monkeypatch, backbone, "encode_images")
    with caplog.at_level(logging.WARNING, logger=build_module.__name__):
        cache = EmbeddingCache.build_or_open(
            doubled, CAMERA, backbone, directory=tmp_path / "c", batch_size=16, prefix=wrong, progress=False
        )
    assert f"frame {len(built) - 1} differs" in caplog.text and "encoding every frame" in caplog.text
    assert spy.items == 2 + 2 * len(built)  # the two checks, then every frame
    np.testing.assert_allclose(cache.patches[: len(built)], built.patches, atol=2e-3)


@pytest.mark.slow
def test_a_prefix_cache_of_another_camera_or_an_unfinished_one_is_not_used(built, doubled, backbone, tmp_path, caplog):
    partial = shutil.copytree(built.directory, tmp_path / "partial")
    header = json.loads((partial / "header.json").read_text())
    (partial / "header.json").write_text(json.dumps({**header, "frames_done": 8}))
    other = shutil.copytree(built.directory, tmp_path / "other")
    (other / "header.json").write_text(json.dumps({**header, "camera_key": "observation.images.other"}))
    for prefix, reason in (
        (partial, "incomplete (8 of"),
        (other, "built for camera 'observation.images.other'"),
        (tmp_path / "missing", "no cache there"),
    ):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger=build_module.__name__):
            cache = EmbeddingCache.build_or_open(
                doubled,
                CAMERA,
                backbone,
                directory=tmp_path / f"c-{prefix.name}",
                batch_size=16,
                prefix=prefix,
                progress=False,
            )
        assert reason in caplog.text and len(cache) == 2 * len(built)
