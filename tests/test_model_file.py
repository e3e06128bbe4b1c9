import io
import json
import zipfile
from dataclasses import fields

import numpy as np
import pytest

from facedetail import ActorModel, load_model, save_model
from facedetail.actor import BuildConfig, build_actor_model
from facedetail.errors import InputError
from facedetail.landmarks import scheme_for
from facedetail.model_file import FORMAT_VERSION, MAX_ARRAY_BYTES
from facedetail.synthetic import synthetic_clip


@pytest.fixture(scope="module")
def tiny_model() -> ActorModel:
    """8 prototypes of the synthetic actor at 128 px (a 90x120 canvas, a 16x16 grid)."""
    frames, points, _ = synthetic_clip(16, 128, seed=0)
    idx = list(range(0, 16, 2))
    config = BuildConfig(grid=16, levels=2, max_regions=4)
    return build_actor_model(
        [frames[i] for i in idx], points[idx], scheme_for(68), config, frame_indices=idx
    )


@pytest.fixture(scope="module")
def tiny_file(tiny_model, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "m.fdm"
    save_model(tiny_model, path)
    return path


def _entries(path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _meta(entries: dict) -> dict:
    return json.loads(entries["meta"].tobytes().decode())


def _write(path, entries: dict, meta: dict | None = None):
    if meta is not None:
        entries = {**entries, "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8)}
    with open(path, "wb") as fh:  # np.savez would append .npz to a name
        np.savez(fh, **entries)
    return path


def _mutant(tiny_file, tmp_path, arrays=None, meta=None):
    """A copy of the tiny model with ``arrays(entries)`` / ``meta(dict)`` applied in place."""
    entries = _entries(tiny_file)
    m = _meta(entries)
    if arrays:
        arrays(entries)
    if meta:
        meta(m)
    return _write(tmp_path / "m.fdm", entries, m)


def test_round_trip_without_pickle(small_model, tmp_path):
    path = tmp_path / "actor.fdm"
    save_model(small_model, path)
    with np.load(path, allow_pickle=False) as z:  # would raise on any object array
        assert "meta" in z.files and "images" in z.files
    back = load_model(path)
    for f in fields(ActorModel):
        a, b = getattr(small_model, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        elif f.name == "timings":
            assert a.keys() == b.keys()
        else:
            assert a == b, f.name


def test_the_model_holds_what_synthesis_needs(small_model):
    m = small_model
    n, (h, w), g = m.n_prototypes, m.canvas_shape, m.config.grid
    assert m.images.shape == (n, h, w, 3)
    assert m.sigma.shape == (n, 16, g, g) and np.isfinite(m.sigma).all()
    assert m.regions.shape == (g, g) and (m.regions[m.tile_face] >= 0).all()
    assert (m.regions[~m.tile_face] == -1).all()
    assert set(np.unique(m.regions[m.tile_face])) == set(range(m.n_regions))
    assert m.face_mask.shape == (h, w) and m.face_mask.mean() > 0.2
    assert (m.skin_mask <= m.face_mask).all()
    assert m.reference.shape == (m.scheme.n_extended, 2)


def _rewrite_meta(src, dst, change):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "meta.npy":
                with zin.open(item) as fh:
                    meta = json.loads(bytes(np.lib.format.read_array(fh)).decode())
                change(meta)
                import io

                buf = io.BytesIO()
                payload = np.frombuffer(json.dumps(meta).encode(), np.uint8)
                np.lib.format.write_array(buf, payload)
                data = buf.getvalue()
            zout.writestr(item, data)


def test_another_format_version_names_both(small_model, tmp_path):
    good = tmp_path / "good.fdm"
    save_model(small_model, good)
    future = tmp_path / "future.fdm"
    _rewrite_meta(good, future, lambda m: m.update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(
        InputError,
        match=rf"format version {FORMAT_VERSION + 1}, this "
        rf"facedetail .* reads version {FORMAT_VERSION}",
    ):
        load_model(future)


def test_unreadable_model_files(tmp_path):
    junk = tmp_path / "junk.fdm"
    junk.write_bytes(b"\x00\x01 definitely not a zip")
    with pytest.raises(InputError, match="not a readable facedetail model"):
        load_model(junk)
    with pytest.raises(InputError, match="no such model file"):
        load_model(tmp_path / "missing.fdm")
    other = tmp_path / "other.npz"
    np.savez(other, meta=np.frombuffer(b'{"format": "x"}', np.uint8))
    with pytest.raises(InputError, match="not a facedetail actor model"):
        load_model(other)


def test_an_interrupted_save_leaves_no_file(small_model, tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np.lib.format, "write_array", boom)
    with pytest.raises(KeyboardInterrupt):
        save_model(small_model, tmp_path / "actor.fdm")
    assert list(tmp_path.iterdir()) == []


def test_a_valid_model_round_trips_exactly(tiny_model, tiny_file):
    back = load_model(tiny_file)
    for f in fields(ActorModel):
        a, b = getattr(tiny_model, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b, f.name


def test_the_mutant_helper_itself_writes_a_loadable_model(tiny_file, tmp_path):
    # Guards the tests below: a refusal must come from the defect, not from the rewrite.
    load_model(_mutant(tiny_file, tmp_path))


def _cut(entries):
    entries["neutral_frame"] = entries["neutral_frame"][:100, :100]


@pytest.mark.parametrize(
    "change,pattern",
    [
        (
            _cut,
            r"m\.fdm: neutral_frame has shape \(100, 100, 3\), expected \(128, 128, 3\) "
            r"\(frame_size\)",
        ),
        (lambda e: e["regions"].__setitem__(e["regions"] >= 0, 7), r"regions has labels in"),
        (lambda e: e["regions"].__setitem__((8, 8), 999), r"regions has labels in \[-1, 999\]"),
        (
            lambda e: e.update(face_mask=e["face_mask"][:-1]),
            r"face_mask has shape \(119, 90\), expected \(120, 90\) \(box height\)",
        ),
        (
            lambda e: e.update(images=e["images"][:7]),
            r"images has shape \(7, 120, 90, 3\), expected \(8, 120, 90, 3\) \(prototype_names\)",
        ),
        (
            lambda e: e["images"].__setitem__((2, 50, 40, 0), np.nan),
            r"m\.fdm: images holds NaN or infinite values",
        ),
        (lambda e: e["images"].__setitem__((2, 50, 40, 1), 7.0), r"images have values in"),
        (
            lambda e: e.update(images=e["images"].astype(np.int16)),
            r"images is of dtype int16, expected float",
        ),
        (
            lambda e: e.update(face_mask=e["face_mask"].astype(np.uint8)),
            r"face_mask is of dtype uint8, expected bool",
        ),
        (
            lambda e: e.update(regions=e["regions"].astype(np.float64)),
            r"regions is of dtype float64, expected int",
        ),
        (lambda e: e.pop("sigma"), r"model file is incomplete: no sigma entry"),
        (lambda e: e.update(extra=np.zeros(3)), r"unexpected entry 'extra'"),
        (lambda e: e.update(sigma=e["sigma"][:, :4]), r"sigma has shape .* \(high bands"),
        (lambda e: e["sigma"].__setitem__((0, 0, 0, 0), -1.0), r"sigma has negative values"),
        (lambda e: e["segments"].__setitem__((3, 1), 75), r"segments has point indices in"),
        (lambda e: e["segments"].__setitem__((3, 1), e["segments"][3, 0]), r"point to itself"),
        (lambda e: e["canvas_points"].__setitem__((1, 3, 0), 1e30), r"canvas_points .* beyond"),
        (lambda e: e.update(skin_mask=~e["skin_mask"]), r"skin_mask reaches outside face_mask"),
        (
            lambda e: e.update(tile_face=np.zeros_like(e["tile_face"])),
            r"tile_face has no face tile",
        ),
        (
            lambda e: e.update(within=e["within"][:, :, None]),
            r"within has shape \(16, 16, 1\), expected \(16, 16\) \(number of axes\)",
        ),
        (lambda e: e.update(images=e["images"].astype(object)), r"images is of dtype object"),
    ],
    ids=[
        "cut-neutral-frame",
        "labels-too-high",
        "label-999",
        "short-face-mask",
        "fewer-images",
        "nan-pixel",
        "pixel-out-of-range",
        "int-images",
        "uint8-mask",
        "float-labels",
        "missing-entry",
        "extra-entry",
        "bands",
        "negative-sigma",
        "segment-index",
        "degenerate-segment",
        "far-point",
        "skin-outside-face",
        "no-face-tile",
        "within-axes",
        "object-array",
    ],
)
def test_a_defective_array_is_refused(tiny_file, tmp_path, change, pattern):
    entries = _entries(tiny_file)
    change(entries)
    path = tmp_path / "m.fdm"
    with open(path, "wb") as fh:
        np.savez(fh, **entries)  # allow_pickle: the object array must be refused, not read
    with pytest.raises(InputError, match=pattern):
        load_model(path)


def test_a_missing_region_label_is_refused(tiny_file, tmp_path):
    def drop_region_0(e):
        r = e["regions"]
        r[r == 0] = 1

    with pytest.raises(InputError, match=r"region 0 has no tile"):
        load_model(_mutant(tiny_file, tmp_path, arrays=drop_region_0))


def _set(key, value):
    return lambda m: m.update({key: value})


@pytest.mark.parametrize(
    "change,pattern",
    [
        (lambda m: m.pop("box"), r"meta has no 'box' field"),
        (lambda m: m.pop("config"), r"meta has no 'config' field"),
        (_set("frame_size", [100, 100]), r"box .* is not inside the 100x100 frame"),
        (_set("box", [100, 0, 90, 120]), r"box \[100, 0, 90, 120\] .* not inside the 128x128"),
        (_set("box", [19, 0, 90, 120.0]), r"box is .* expected \[x, y, width, height\]"),
        (_set("prototype_names", "abc"), r"meta prototype_names is a JSON str, expected list"),
        (_set("prototype_frames", [0, 1, 2]), r"prototype_frames has 3 entries, prototype_names 8"),
        (_set("prototype_frames", [0, 1, 2, 3, 4, 5, 6, -7]), r"integers >= 0"),
        (_set("timings", {"align": float("nan")}), r"timings 'align' is nan"),
        (_set("scheme", {"name": "dlib68", "n_points": 67, "stable": [1, 2]}), r"expected 68"),
        (
            _set("scheme", {"name": "dlib68_iris", "n_points": 68, "stable": [1, 2]}),
            r"m\.fdm: meta scheme dlib68_iris has 68 points, expected 70",
        ),
        (_set("scheme", {"name": "blob", "n_points": 68, "stable": [1, 2]}), r"scheme name 'blob'"),
        (_set("scheme", {"name": "dlib68", "n_points": 68, "stable": [1, 99]}), r"stable must"),
        (_set("scheme", {"name": "dlib68", "n_points": 68, "stable": [5, 5, 5]}), r"2 distinct"),
        (_set("scheme", {"name": "markers", "n_points": True, "stable": [0, 1]}), r"n_points is"),
        (lambda m: m["config"].update(grid=200), r"meta config: --grid must be an integer in"),
        (lambda m: m["config"].update(k1=float("nan")), r"meta config: --k1 must be a finite"),
        (
            lambda m: m["config"].update(grid=32),
            r"tile_face has shape \(16, 16\), expected \(32, 32\) \(config grid\)",
        ),
        (lambda m: m["config"].update(levels=3), r"sigma has shape .* \(high bands"),
        (lambda m: m["config"].pop("warp"), r"meta config has no 'warp'"),
        (lambda m: m["config"].update(speed=3), r"meta config has an unknown field 'speed'"),
        (lambda m: m["config"].update(texture="dense"), r"meta config: --texture must be one of"),
        (lambda m: m["config"].update(texture=1), r"meta config: --texture must be one of"),
        (_set("surprise", 1), r"meta has an unexpected field 'surprise'"),
        (_set("format", "other"), r"not a facedetail actor model"),
        (_set("format_version", "1"), r"model format version '1', this facedetail"),
    ],
)
def test_a_defective_meta_field_is_refused(tiny_file, tmp_path, change, pattern):
    with pytest.raises(InputError, match=pattern):
        load_model(_mutant(tiny_file, tmp_path, meta=change))


@pytest.mark.parametrize(
    "meta,pattern",
    [
        (b"[1, 2, 3]", r"m\.fdm: not a facedetail actor model \(meta is a JSON list"),
        (b'{"format": "facedetail-actor-model", "format_version": 1}', r"meta has no 'fa"),
        (b"\xff\xfe not utf-8", r"meta is not UTF-8 JSON"),
        (b"[" * 100000, r"meta is not UTF-8 JSON"),
    ],
)
def test_a_meta_that_is_no_object_or_lacks_keys_is_refused(tiny_file, tmp_path, meta, pattern):
    entries = {**_entries(tiny_file), "meta": np.frombuffer(meta, np.uint8)}
    with pytest.raises(InputError, match=pattern):
        load_model(_write(tmp_path / "m.fdm", entries))


def test_unreadable_files_are_refused_without_mentioning_pickle(tiny_file, tmp_path):
    empty = tmp_path / "empty.fdm"
    empty.write_bytes(b"")
    text = tmp_path / "text.fdm"
    text.write_text("a model, honestly\n" * 20)
    truncated = tmp_path / "truncated.fdm"
    truncated.write_bytes(tiny_file.read_bytes()[: tiny_file.stat().st_size // 2])
    other = tmp_path / "other.fdm"
    with zipfile.ZipFile(other, "w") as zf:
        zf.writestr("readme.txt", "hello")
    cases = {
        empty: r"empty\.fdm: not a facedetail model \(the file is empty, 0 bytes\)",
        text: r"text\.fdm: not a readable facedetail model \(File is not a zip file\)",
        truncated: r"truncated\.fdm: not a readable facedetail model",
        other: r"other\.fdm: unexpected entry 'readme\.txt'",
    }
    for path, pattern in cases.items():
        with pytest.raises(InputError, match=pattern) as info:
            load_model(path)
        assert "pickle" not in str(info.value) and "\n" not in str(info.value)


def test_a_zip_without_meta_is_no_model(tmp_path):
    path = tmp_path / "arrays.fdm"
    _write(path, {"images": np.zeros((2, 2))})
    with pytest.raises(InputError, match=r"not a facedetail actor model \(it has no meta entry\)"):
        load_model(path)


def test_a_version_mismatch_names_both_versions(tiny_file, tmp_path):
    path = _mutant(tiny_file, tmp_path, meta=_set("format_version", FORMAT_VERSION + 1))
    with pytest.raises(InputError, match=rf"format version {FORMAT_VERSION + 1}, this facedetail"):
        load_model(path)


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, allow_pickle=False)
    return buf.getvalue()


def test_a_huge_declared_array_is_refused_before_it_is_read(tiny_file, tmp_path):
    # The meta claims a 16384x16384 canvas, and images a header of (8, 16384, 16384, 3)
    # float32 (34 GB) in front of no data: refused from the header, nothing allocated.
    meta = _meta(_entries(tiny_file))
    meta.update(frame_size=[16384, 16384], box=[0, 0, 16384, 16384])
    header = io.BytesIO()
    shape = (8, 16384, 16384, 3)
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f4", "fortran_order": False, "shape": shape}
    )
    path = tmp_path / "bomb.fdm"
    with zipfile.ZipFile(tiny_file) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            if item.filename == "images.npy":
                zout.writestr(item.filename, header.getvalue())
            elif item.filename == "meta.npy":
                payload = np.frombuffer(json.dumps(meta).encode(), np.uint8)
                zout.writestr(item.filename, _npy_bytes(payload))
            else:
                zout.writestr(item, zin.read(item.filename))
    with pytest.raises(InputError, match=r"bomb\.fdm: images is 25\.8 GB, more than a model"):
        load_model(path)
    assert np.prod(shape) * 4 > MAX_ARRAY_BYTES


def test_a_member_shorter_than_its_header_says_is_refused(tiny_file, tmp_path):
    path = tmp_path / "short.fdm"
    with zipfile.ZipFile(tiny_file) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item.filename, data[:-8] if item.filename == "sigma.npy" else data)
    with pytest.raises(InputError, match=r"sigma holds \d+ data bytes, its header declares"):
        load_model(path)


def test_a_markers_model_with_repeated_stable_points_loads(tmp_path):
    # The checks are not dlib-only: 38 of the synthetic points as markers, one stable
    # index given twice (scheme_for keeps repeats), Delaunay segments.
    frames, points, _ = synthetic_clip(16, 128, seed=0)
    idx = list(range(0, 16, 2))
    subset = [*range(0, 68, 2), 33, 35, 39, 45]
    scheme = scheme_for(len(subset), stable=(17, 17, 18, 19, 20))
    config = BuildConfig(grid=16, levels=2, max_regions=4)
    model = build_actor_model(
        [frames[i] for i in idx], points[idx][:, subset], scheme, config, frame_indices=idx
    )
    save_model(model, tmp_path / "markers.fdm")
    back = load_model(tmp_path / "markers.fdm")
    assert back.scheme == scheme and back.scheme.name == "markers"
    np.testing.assert_array_equal(back.segments, model.segments)


def test_a_model_from_before_the_align_option_loads_as_beier_neely(tiny_file, tmp_path):
    """Files written before the ``align`` option were aligned by Beier–Neely."""
    path = _mutant(tiny_file, tmp_path, meta=lambda m: m["config"].pop("align"))
    assert load_model(path).config.align == "beier_neely"


def test_a_model_from_before_texture_alignment_loads_as_none(tiny_file, tmp_path):
    """Files written before the ``texture`` option had no texture alignment."""
    path = _mutant(tiny_file, tmp_path, meta=lambda m: m["config"].pop("texture"))
    assert load_model(path).config.texture == "none"


def test_the_texture_option_round_trips(tiny_file, tmp_path):
    path = _mutant(tiny_file, tmp_path, meta=lambda m: m["config"].update(texture="flow"))
    model = load_model(path)
    assert model.config.texture == "flow"
    save_model(model, tmp_path / "again.fdm")
    assert load_model(tmp_path / "again.fdm").config.texture == "flow"


def test_a_gaze_model_keeps_its_scheme_name(tmp_path):
    """70 points named dlib68_iris read back as dlib68_iris, not as 70 markers."""
    frames, points, _ = synthetic_clip(16, 128, seed=0)
    irises = np.stack([points[:, 36:42].mean(1), points[:, 42:48].mean(1)], axis=1)
    idx = list(range(0, 16, 2))
    scheme = scheme_for(70, name="dlib68_iris")
    config = BuildConfig(grid=16, levels=2, max_regions=4)
    pts = np.concatenate([points, irises], axis=1)[idx]
    model = build_actor_model([frames[i] for i in idx], pts, scheme, config, frame_indices=idx)
    save_model(model, tmp_path / "gaze.fdm")
    back = load_model(tmp_path / "gaze.fdm")
    assert back.scheme == scheme and back.reference.shape == (85, 2)
    # the meta's n_points is read with the name: 70 markers stay markers
    assert _meta(_entries(tmp_path / "gaze.fdm"))["scheme"]["name"] == "dlib68_iris"
