import json
import zipfile
from dataclasses import fields

import numpy as np
import pytest

from facedetail import ActorModel, load_model, save_model
from facedetail.errors import InputError
from facedetail.model_file import FORMAT_VERSION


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

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        save_model(small_model, tmp_path / "actor.fdm")
    assert list(tmp_path.iterdir()) == []
