"""Evaluation metrics and modes, on the synthetic actor where the truth is exact."""

from pathlib import Path

import numpy as np
import pytest

from facedetail.actor import build_actor_model
from facedetail.evaluation import Evaluator, held_out_frames, summarize, worst_index
from facedetail.landmarks import scheme_for
from facedetail.prototypes import select_prototypes
from facedetail.synthesis import Synthesizer
from facedetail.synthetic import synthetic_clip


@pytest.fixture(scope="module")
def synthetic_setup():
    frames, points, _ = synthetic_clip(60, 192, seed=0)
    scheme = scheme_for(68)
    idx = select_prototypes(points, scheme.stable, 10)
    model = build_actor_model([frames[i] for i in idx], points[idx], scheme, frame_indices=idx)
    synth = Synthesizer(model)
    return frames, points, model, Evaluator(model, synth)


def test_a_frame_compared_with_itself_is_perfect(synthetic_setup):
    frames, points, _, ev = synthetic_setup
    posed = ev.pose_normalized(frames[30], points[30])
    m = ev.compare(posed, ev.truth(posed, points[30]))
    assert m["ssim"] == pytest.approx(1.0)
    assert m["detail"] == pytest.approx(1.0) and m["detail_corr"] == pytest.approx(1.0)
    assert m["sharpness"] == pytest.approx(1.0) and m["sigma_error"] == pytest.approx(0.0)
    assert m["psnr"] > 100
    assert m["delta_e"] == pytest.approx(0.0, abs=1e-9) and m["lip_chroma"] == pytest.approx(1.0)


def test_colour_metrics_see_pale_lips_that_luminance_misses(synthetic_setup):
    """Desaturating the lips keeps their luminance but moves delta_e and lip_chroma."""
    import cv2

    frames, points, model, ev = synthetic_setup
    posed = ev.pose_normalized(frames[30], points[30])
    truth = ev.truth(posed, points[30])
    ycc = cv2.cvtColor(posed, cv2.COLOR_RGB2YCrCb).astype(np.float64)
    x0, y0, w, h = model.box
    lips = np.zeros(posed.shape[:2], bool)
    lips[y0 : y0 + h, x0 : x0 + w] = truth.lips
    ycc[lips, 1:] = 128 + 0.3 * (ycc[lips, 1:] - 128)  # the same Y, a third of the colour
    pale = cv2.cvtColor(np.clip(ycc, 0, 255).astype(np.uint8), cv2.COLOR_YCrCb2RGB)
    m = ev.compare(pale, truth)
    assert truth.lips.sum() > 50
    assert m["lip_chroma"] < 0.6 and m["delta_e"] > 0.1
    assert m["ssim"] > 0.99  # what the luminance metrics see: almost nothing


@pytest.mark.parametrize("align", ["piecewise_affine", "beier_neely"])
def test_warp_only_is_near_the_truth_and_above_every_synthesis(synthetic_setup, align):
    """The model aligned by each warp, synthesized with the same one (as the defaults pair them)."""
    from facedetail.actor import BuildConfig

    frames, points, model, _ = synthetic_setup
    if model.config.align != align:
        idx = model.prototype_frames
        model = build_actor_model(
            [frames[i] for i in idx], points[idx], model.scheme, BuildConfig(align=align),
            frame_indices=idx,
        )  # fmt: skip
    evw = Evaluator(model, Synthesizer(model).replace(warp=align))
    held = held_out_frames(len(frames), model.prototype_frames, np.ones(len(frames), bool), 3)
    assert held and all(min(abs(h - p) for p in model.prototype_frames) >= 3 for h in held)
    scores = {mode: [] for mode in ("warp_only", "enhance", "blend")}
    for k in held[:6]:
        truth = evw.truth(evw.pose_normalized(frames[k], points[k]), points[k])
        for mode in scores:
            scores[mode].append(evw.compare(evw.synthesize(mode, frames[k], points[k]), truth))
    mean = {mode: {k: np.mean([s[k] for s in v]) for k in v[0]} for mode, v in scores.items()}
    # The ceiling: above every synthesis, detail kept.
    for metric in ("ssim", "detail_corr"):
        assert mean["warp_only"][metric] > max(mean["enhance"][metric], mean["blend"][metric])
    assert mean["warp_only"]["detail"] > 0.85
    if align == "piecewise_affine":
        # One mesh both ways: the round trip is all but the identity (measured 0.99).
        assert mean["warp_only"]["detail_corr"] > 0.95
    else:
        # Beier-Neely's round trip nearly undoes itself (measured 0.82) but leaves the
        # prototypes' pores misaligned, so blending blurs them and enhance keeps more
        # (measured 0.95 against 0.78).  Aligned by the mesh, the synthetic actor's skin
        # lines up exactly and blend keeps it too (0.99): only real skin then tells.
        assert mean["warp_only"]["detail_corr"] > 0.8
        assert mean["enhance"]["detail"] > mean["blend"]["detail"]


def test_flicker_of_the_truth_is_one(synthetic_setup):
    frames, points, _, ev = synthetic_setup
    posed = [ev.pose_normalized(f, p) for f, p in zip(frames[:8], points[:8], strict=True)]
    assert ev.flicker(iter(posed), ev.high_band_change(posed)) == pytest.approx(1.0)


def test_regions_separate_what_moves_independently(synthetic_setup):
    """The mouth corners and the brows move by independent parameters."""
    _, _, model, _ = synthetic_setup
    from facedetail.regions import tile_edges

    rows, cols = tile_edges(model.canvas_shape, model.config.grid)

    def region_at(p):
        r = np.searchsorted(rows, p[1], side="right") - 1
        c = np.searchsorted(cols, p[0], side="right") - 1
        return model.regions[r, c]

    ref = model.reference
    assert region_at(ref[48]) != region_at(ref[19])
    assert region_at(ref[54]) != region_at(ref[24])


def test_summaries_pick_the_worst_frame_per_metric():
    assert worst_index([0.9, 0.5, 0.8], "ssim") == 1
    assert worst_index([0.9, 1.6, 0.8], "detail") == 1
    assert worst_index([0.1, 0.3, 0.2], "sigma_error") == 1
    s = summarize([1.0, 2.0, 4.0], "sigma_error")
    assert s == {"mean": pytest.approx(7 / 3), "median": 2.0, "worst": 4.0}


def test_the_goal_check_reports_each_condition():
    from facedetail.report import goal_check, report_markdown

    def stat(v):
        return {"mean": v, "median": v, "worst": v}

    modes = {
        "enhance": {"detail": stat(0.95), "detail_corr": stat(0.70), "ssim": stat(0.925)},
        "blend": {"detail": stat(0.6), "detail_corr": stat(0.65), "ssim": stat(0.94)},
        "regional_blend": {"detail": stat(0.6), "detail_corr": stat(0.6), "ssim": stat(0.94)},
    }
    assert [ok for _, _, ok in goal_check(modes)] == [True, True, False]
    report = {
        "clip": "c.mp4",
        "frames_evaluated": 3,
        "min_gap": 5,
        "prototypes": 4,
        "regions": 2,
        "modes": modes,
    }
    text = report_markdown(report, [])
    assert "| enhance | ssim 0.925 >= regional_blend's 0.940 - 0.01 | **no** |" in text
    assert "Blending averages the prototypes' own parts away" in text


@pytest.mark.parametrize(
    "kwargs,pattern",
    [
        ({"modes": ("blend", "blend")}, "--modes lists blend more than once"),
        ({"modes": ("blend", "sharpest")}, r"unknown mode\(s\) sharpest"),
        ({"modes": ()}, r"unknown mode\(s\) \(none\)"),
        ({"min_gap": -1}, "--min-gap must be from 0 to"),
        ({"max_frames": -1}, "--max-frames must be from 1 to"),
        ({"max_frames": 0}, "--max-frames must be from 1 to"),
    ],
)
def test_evaluation_config_is_checked_before_any_work(kwargs, pattern):
    from facedetail.errors import InputError
    from facedetail.evaluation import EvaluationConfig

    with pytest.raises(InputError, match=pattern):
        EvaluationConfig(**kwargs).validate()


def test_zooms_cover_the_mouth_and_the_eyes():
    from _synthetic_model import synthetic_model

    from facedetail.evaluation import zooms

    s = synthetic_model()
    crops = zooms(s.model, s.points[10])
    h, w = s.model.canvas_shape
    assert len(crops) == 2
    (my, mx), (ey, ex) = crops
    assert 0 <= ey.start < ey.stop <= my.stop <= h and my.start > ey.start  # mouth below the eyes
    assert 0 <= mx.start < mx.stop <= w and 0 <= ex.start < ex.stop <= w


def test_run_evaluation_on_the_synthetic_actor():
    from _synthetic_model import synthetic_model

    from facedetail.evaluation import EvaluationConfig, run_evaluation
    from facedetail.io import Track

    s = synthetic_model()

    class Clip:
        kind, fps, path = "video", 30.0, Path("synthetic.mp4")

        @property
        def names(self):
            return [f"frame {i}" for i in range(len(s.frames))]

        def __len__(self):
            return len(s.frames)

        def read(self, idx):
            return [s.frames[i] for i in idx]

    track = Track(s.points, np.ones(len(s.points), bool))
    config = EvaluationConfig(("enhance", "blend", "auto"), min_gap=3, max_frames=4, flicker=False)
    result = run_evaluation(Clip(), track, Synthesizer(s.model), config, points_note="exact")
    r = result.report
    assert r["frames_evaluated"] == 4 and r["sampled"] and r["settings"]["points"] == "exact"
    assert set(r["modes"]) == {"enhance", "blend", "auto"}
    assert set(r["auto_threshold_sweep"]) == {"0.4", "0.6", "0.8"}
    assert 0.5 < r["modes"]["enhance"]["ssim"]["mean"] <= 1.0
    assert all(len(v) == 4 for v in result.per_frame["blend"].values())
    for img in result.pictures.values():
        assert img.ndim == 3 and img.dtype == np.uint8 and img.std() > 10


def test_the_compared_real_frame_comes_in_the_models_frame_size():
    # `synthesize --from VIDEO --compare` with a video of another size than the model's
    # concatenated arrays of two heights (an internal error) before pose_normalized gave
    # the real frame the actor's frame size.
    from _synthetic_model import synthetic_model

    from facedetail.evaluation import pose_normalized

    sm = synthetic_model()
    small = np.ascontiguousarray(sm.frames[0][::2, ::2])  # a video half the model's size
    out = pose_normalized(sm.model, small, sm.points[0] / 2)
    assert out.shape[:2] == tuple(sm.model.frame_size)
