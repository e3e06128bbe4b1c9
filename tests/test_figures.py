"""The inspection pictures show what they claim, on the synthetic actor."""

import imageio.v3 as iio
import numpy as np
from _synthetic_model import synthetic_model

from facedetail.figures import (
    prototypes_figure,
    reference_picture,
    regions_figure,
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
