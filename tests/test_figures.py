"""The inspection pictures show what they claim, on the synthetic actor."""

import imageio.v3 as iio
import numpy as np
from _synthetic_model import synthetic_model

from facedetail.figures import (
    flow_colours,
    prototypes_figure,
    reference_picture,
    regions_figure,
    skin_patches,
    texture_figures,
    texture_flip_gif,
    write_inspection,
)


def test_the_region_map_labels_every_region_once():
    model = synthetic_model().model
    fig = regions_figure(model)
    labels = sorted(int(t.get_text()) for t in fig.axes[1].texts)
    assert labels == list(range(model.n_regions))
    assert f"{model.n_regions} regions" in fig.axes[1].get_title()


def test_the_prototype_sheet_has_one_titled_panel_per_prototype():
    model = synthetic_model().model
    titled = [ax for ax in prototypes_figure(model).axes if ax.get_title()]
    assert len(titled) == model.n_prototypes
    assert titled[0].get_title().startswith("neutral: ")


def test_inspection_pictures_are_written_and_not_blank(tmp_path):
    model = synthetic_model().model
    paths = write_inspection(model, tmp_path)
    assert {p.name for p in paths} >= {"regions.png", "prototypes.png", "pyramid.png"}
    for path in paths:
        img = iio.imread(path)
        assert img.ndim == 3 and min(img.shape[:2]) > 200 and img.std() > 10, path.name


def test_no_reference_picture_without_the_source_clip():
    model = synthetic_model().model  # built from frames in memory: no source file
    assert reference_picture(model) is None
    assert np.isfinite(model.canvas_points).all()


def test_flow_colours_code_direction_by_hue_and_magnitude_by_brightness():
    flow = np.array([[[1.0, 0.0], [0.0, 1.0], [-0.5, 0.0], [0.0, 0.0]]])
    rgb = flow_colours(flow, 1.0)
    np.testing.assert_allclose(rgb[0, 0], [1, 0, 0])  # +x is red at full brightness
    assert rgb[0, 1].argmax() != 0  # +y is another hue
    np.testing.assert_allclose(rgb[0, 2].max(), 0.5)  # half the limit is half as bright
    assert rgb[0, 3].max() == 0


def test_skin_patches_lie_on_the_forehead_and_cheeks_of_the_face():
    from facedetail.alignment import face_mask

    model = synthetic_model().model
    patches = skin_patches(model.scheme, model.reference, 100.0)
    assert len(patches["forehead"]) == 3 and len(patches["cheek"]) == 2
    ref = model.reference
    for _x, y, side in patches["forehead"]:
        assert y < ref[17:27, 1].min() and side == 12  # above the brows
    for _x, y, _ in patches["cheek"]:
        assert ref[36:48, 1].max() < y < ref[48:60, 1].min()  # below the eyes, above the lips
    face = face_mask(model.canvas_shape, model.scheme, ref)
    for x, y, _ in patches["forehead"] + patches["cheek"]:
        assert face[y, x]


def test_the_flip_gif_has_two_frames_neutral_then_the_prototype():
    rng = np.random.default_rng(0)
    neutral = rng.random((60, 60)).astype(np.float32)
    before = np.roll(neutral, 2, axis=1)
    gif = texture_flip_gif(neutral, before, neutral, (30, 30, 20), zoom=2, scale=1)
    frames = iio.imread(gif, index=None, extension=".gif")
    assert frames.shape[0] == 2 and frames.shape[1] == 40
    grey = frames[..., 0] if frames.ndim == 4 else frames
    half = grey.shape[2] // 2
    # Frame 1 is the neutral on both sides; in frame 2 only the left (before) differs.
    assert np.abs(grey[0, 20:, :half].astype(int) - grey[1, 20:, :half]).mean() > 20
    right = slice(half + 3, None)
    assert np.abs(grey[0, 20:, right].astype(int) - grey[1, 20:, right]).mean() < 1


def test_texture_pictures_from_the_source_clip(tmp_path):
    import dataclasses

    synth = synthetic_model()
    clip = tmp_path / "clip"
    clip.mkdir()
    for i, frame in enumerate(synth.frames):
        iio.imwrite(clip / f"{i:03d}.png", frame)
    model = dataclasses.replace(synth.model, source=str(clip))
    out = texture_figures(model)
    assert set(out) == {
        "texture_flow.png",
        "texture_flip.png",
        "texture_flip_forehead.gif",
        "texture_flip_cheek.gif",
    }
    titled = [ax for ax in out["texture_flow.png"].axes if "median" in ax.get_title()]
    assert len(titled) == model.n_prototypes
    assert "NOT applied" in out["texture_flow.png"]._suptitle.get_text()
    paths = write_inspection(model, tmp_path / "out", out)
    assert (tmp_path / "out" / "texture_flip_cheek.gif").stat().st_size > 100
    assert len(paths) == 6 + 4
    # A changed source (another neutral frame) gives no pictures rather than wrong ones.
    iio.imwrite(clip / f"{synth.prototypes[0]:03d}.png", synth.frames[5])
    assert texture_figures(model) is None
