"""The lid correction: dlib's lids moved to the eye opening the image shows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import clip_path

from facedetail.errors import InputError
from facedetail.tracking import (
    DEFAULT_SMOOTH,
    DlibTracker,
    IrisTracker,
    LidTracker,
    correct_lids,
    eye_apertures,
    gaze_tracker,
    track_frames,
)
from facedetail.tracking._lids import (
    APERTURE_SCALE,
    LOWER_SHARE,
    REFLECTION_SOFTNESS,
    REFLECTION_THRESHOLD,
    check_eye_shapes,
    closed_gaps,
    eye_reflections,
    keep_closed,
    uncross_lids,
)

WIDTH = 60
#: A loose dlib outline of a level eye 60 px wide: lid gap 18 px (0.3 eye widths).
LOOSE_EYE = np.array([[30, 50], [50, 39], [70, 39], [90, 50], [70, 57], [50, 57]], float)


def gap(points: np.ndarray, first: int = 36) -> float:
    """Mean lid gap of a level eye (points first..first+5), in eye widths."""
    p = points[first : first + 6]
    return float(((p[5, 1] - p[1, 1]) + (p[4, 1] - p[2, 1])) / 2 / (p[3, 0] - p[0, 0]))


def eye_image(aperture: float, sclera: int = 225) -> tuple[np.ndarray, np.ndarray]:
    """A drawn eye (skin, sclera, an iris disc, a lash line) opened ``aperture`` eye widths.

    Both eyes of the returned points are the same loose outline, :data:`LOOSE_EYE`.  The
    skin is 150 grey levels; a ``sclera`` brighter than the skin shows as bright slivers
    between the iris and the lashes (:func:`eye_reflections` reads them), a dimmer one
    (a shaded eye) does not.
    """
    h, w = 100, 140
    img = np.full((h, w), 150, np.float32)
    x = np.arange(30, 91)
    t = (x - 30) / WIDTH
    up = 50 - 0.6 * aperture * WIDTH * np.sin(np.pi * t)
    lo = 50 + 0.4 * aperture * WIDTH * np.sin(np.pi * t)
    if aperture > 0:
        poly = np.concatenate([np.stack([x, up], 1), np.stack([x, lo], 1)[::-1]])
        opening = np.zeros((h, w), np.uint8)
        cv2.fillPoly(opening, [np.round(poly * 16).astype(np.int32)], 1, shift=4)
        iris = np.zeros((h, w), np.uint8)
        cv2.circle(iris, (60, 50), round(0.24 * WIDTH), 1, -1)
        img[opening > 0] = sclera
        img[(opening > 0) & (iris > 0)] = 70
    lash = np.round(np.stack([x, up], 1) * 16).astype(np.int32)
    cv2.polylines(img, [lash], False, 60, 2, shift=4)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    frame = np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    points = np.zeros((68, 2))
    points[36:42] = points[42:48] = LOOSE_EYE
    return frame, points


# ------------------------------------------------------------------ drawn eyes
def test_an_open_eye_keeps_dlibs_lids():
    frame, points = eye_image(0.35)
    np.testing.assert_array_equal(correct_lids(frame, points), points)


def seen_open(reflection: float) -> float:
    """The share of the closing an eye's reflection strength takes back (0 to 1)."""
    return float(np.clip((reflection - REFLECTION_THRESHOLD) / REFLECTION_SOFTNESS + 0.5, 0, 1))


def with_spot(frame: np.ndarray, grey: int, x: int = 62, y: int = 49) -> np.ndarray:
    """``frame`` with a 2x2 px spot of ``grey`` (a catchlight) at (x, y)."""
    out = frame.copy()
    out[y : y + 2, x : x + 2] = grey
    return out


@pytest.mark.parametrize("aperture", [0.17, 0.1])
def test_a_narrowed_eye_without_bright_details_closes_to_its_aperture(aperture):
    frame, points = eye_image(aperture, sclera=110)  # a shaded eye: no catchlight, dim sclera
    reflection = eye_reflections(frame, points)[0]
    assert reflection < REFLECTION_THRESHOLD - REFLECTION_SOFTNESS / 2  # nothing vouches
    out = correct_lids(frame, points)
    assert gap(points) == pytest.approx(0.3)
    assert gap(out) == pytest.approx(APERTURE_SCALE * eye_apertures(frame, points)[0])
    assert gap(out) < aperture
    assert gap(out, 42) == pytest.approx(gap(out))


@pytest.mark.parametrize("aperture", [0.1, 0.17])
def test_a_narrowed_eye_showing_bright_sclera_keeps_dlibs_lids(aperture):
    frame, points = eye_image(aperture)  # sclera 225 > skin 150: bright slivers in the slit
    assert APERTURE_SCALE * eye_apertures(frame, points)[0] < gap(points)  # it would close
    assert eye_reflections(frame, points)[0] > REFLECTION_THRESHOLD + REFLECTION_SOFTNESS / 2
    np.testing.assert_array_equal(correct_lids(frame, points), points)


def test_a_catchlight_keeps_an_eye_that_reads_shut_open():
    frame, points = eye_image(0.0)  # a lash line only
    lit = with_spot(frame, 255)
    assert APERTURE_SCALE * eye_apertures(lit, points)[0] < 0.02  # the rows read it shut
    assert eye_reflections(lit, points)[0] > REFLECTION_THRESHOLD + REFLECTION_SOFTNESS / 2
    np.testing.assert_array_equal(correct_lids(lit, points), points)


def test_a_faint_spot_takes_back_part_of_the_closing():
    frame, points = eye_image(0.0)
    lit = with_spot(frame, 160)
    share = seen_open(eye_reflections(lit, points)[0])
    assert 0.2 < share < 0.8
    out = correct_lids(lit, points)
    # Aperture 0: the gap kept is the share taken back of dlib's 0.3.
    assert gap(out) == pytest.approx(share * 0.3)
    assert gap(out, 42) == pytest.approx(gap(out))


def test_bright_things_that_are_no_reflection_do_not_stop_a_shut_eye_closing():
    frame, points = eye_image(0.0)
    outside = with_spot(frame, 255, x=60, y=20)  # a spot on the brow, outside the outline
    broad = frame.copy()
    broad[52:66] = 230  # a lit lower lid: bright skin wider than a highlight
    for img in (outside, broad):
        assert eye_reflections(img, points)[0] < REFLECTION_THRESHOLD - REFLECTION_SOFTNESS / 2
        assert gap(correct_lids(img, points)) == pytest.approx(0.0, abs=1e-9)


def test_reflections_of_flat_skin_and_a_catchlight():
    frame, points = eye_image(0.0)
    assert eye_reflections(frame, points).tolist() == [0.0, 0.0]
    flat = np.full_like(frame, 100)
    lit = with_spot(flat, 200)  # 100 grey levels over skin of 100: about 1 after resampling
    r = eye_reflections(lit, points)
    assert r[0] == r[1] and 0.5 < r[0] <= 1.0


def test_a_shut_eye_closes_to_a_line_the_upper_lid_dropping():
    frame, points = eye_image(0.0)
    assert eye_apertures(frame, points).tolist() == [0.0, 0.0]
    out = correct_lids(frame, points)
    assert gap(out) == pytest.approx(0.0, abs=1e-9)
    # The upper lid falls 1 - LOWER_SHARE of the 18 px, the lower rises the rest.
    assert out[37, 1] - points[37, 1] == pytest.approx((1 - LOWER_SHARE) * 18)
    assert points[41, 1] - out[41, 1] == pytest.approx(LOWER_SHARE * 18)


def test_only_the_lid_points_move():
    frame, points = eye_image(0.0)
    points[:36] = np.column_stack([np.arange(36), np.arange(36)])
    points[48:] = np.column_stack([np.arange(20), np.arange(20)])
    moved = np.flatnonzero((correct_lids(frame, points) != points).any(axis=1))
    assert moved.tolist() == [37, 38, 40, 41, 43, 44, 46, 47]


def test_apertures_grow_with_the_opening():
    readings = [eye_apertures(*eye_image(a))[0] for a in (0.0, 0.1, 0.17, 0.25, 0.35)]
    assert np.all(np.diff(readings) > 0), readings


def test_crossed_lids_meet_where_they_cross():
    frame, points = eye_image(0.0)
    points[[37, 38, 43, 44], 1] = 60.0  # upper lid 3 px below the lower (57)
    out = correct_lids(frame, points)
    assert out[[37, 38, 40, 41, 43, 44, 46, 47], 1].tolist() == [58.5] * 8
    assert out[[37, 41], 0].tolist() == [50.0, 50.0]  # along the corner line: where they were


def test_uncross_lids_keeps_open_pairs_and_faces_without_eyes():
    _, points = eye_image(0.0)
    track = np.stack([points, points, np.full_like(points, np.nan)])
    track[1, 38, 1] = 58.0  # only the pair 38-40 crosses, by 1 px
    out = uncross_lids(track)
    np.testing.assert_array_equal(out[0], points)
    assert out[1, [38, 40]].tolist() == [[70.0, 57.5], [70.0, 57.5]]
    rest = np.delete(np.arange(68), [38, 40])
    np.testing.assert_array_equal(out[1, rest], points[rest])
    assert np.isnan(out[2]).all()
    with pytest.raises(InputError, match=r"to uncross the lids, got shape \(40, 2\)"):
        uncross_lids(points[:40])


def test_the_trackers_finish_uncrosses_smoothed_lids():
    _, points = eye_image(0.0)
    crossed = points.copy()
    crossed[[37, 38], 1] = 58.0
    out = LidTracker(DlibTracker()).finish(crossed[None])
    assert out[0, [37, 41], 1].tolist() == [57.5, 57.5]
    # With the irises, the lids are uncrossed before the irises are put inside them.
    iris = np.vstack([crossed, [[60.0, 50.0], [60.0, 50.0]]])
    out = gaze_tracker(DlibTracker(), gaze=True, lids=True).finish(iris[None])
    assert out[0, [37, 41], 1].tolist() == [57.5, 57.5]
    # The right iris on the shut eye's lid line (the smoothing had it 7.5 px above).
    assert out[0, 68].tolist() == pytest.approx([60.0, 57.5])


class FixedEyes:
    """A ``dlib68`` tracker that finds :data:`LOOSE_EYE` in every frame (dlib's loose outline)."""

    scheme_name, n_points = "dlib68", 68

    def __call__(self, frame):
        return eye_image(0.0)[1]

    def reset(self):
        pass


def test_closed_gaps_name_the_pairs_the_correction_closed():
    frame, points = eye_image(0.0)
    shut = closed_gaps(points, correct_lids(frame, points))
    assert shut == pytest.approx([gap(correct_lids(frame, points))] * 4, abs=1e-9)
    opened, points = eye_image(0.35)
    assert np.isnan(closed_gaps(points, correct_lids(opened, points))).all()


def test_keep_closed_closes_only_wider_pairs_and_moves_the_upper_lid_most():
    _, points = eye_image(0.0)  # every pair 18 px apart, the eyes 60 px wide
    bound = np.array([[0.1, 0.5, np.nan, 0.0]])
    out = keep_closed(points[None], bound)[0]
    assert out[41, 1] - out[37, 1] == pytest.approx(6.0)  # 0.1 eye widths
    assert out[37, 1] - points[37, 1] == pytest.approx((1 - LOWER_SHARE) * 12.0)
    np.testing.assert_array_equal(out[[38, 40, 43, 47]], points[[38, 40, 43, 47]])  # wide enough
    assert out[46, 1] == pytest.approx(out[44, 1])  # shut
    rest = [i for i in range(68) if i not in (37, 41, 44, 46)]
    np.testing.assert_array_equal(out[rest], points[rest])


def test_the_finish_keeps_a_short_blinks_corrected_lids():
    # Open, open, a one-frame blink, open, open, tracked frame by frame; then a smoothed
    # track whose blink the smoothing pulled back to dlib's loose lids: the finish shuts it
    # again as far as the correction did, and leaves the frames it did not correct.
    frames = [eye_image(a)[0] for a in (0.35, 0.35, 0.0, 0.35, 0.35)]
    tracker = LidTracker(FixedEyes())
    corrected = [tracker(f) for f in frames]
    smoothed = np.stack([eye_image(0.0)[1]] * 5)
    smoothed[:, :36] += 0.25  # the smoothing moves other points too: they stay
    out = tracker.finish(smoothed)
    assert gap(corrected[2]) < 0.05 < gap(smoothed[2])
    assert gap(out[2]) == pytest.approx(gap(corrected[2]), abs=1e-9)
    np.testing.assert_array_equal(out[[0, 1, 3, 4]], smoothed[[0, 1, 3, 4]])
    np.testing.assert_array_equal(out[2, :36], smoothed[2, :36])
    # The records are used once: the next track starts afresh.
    np.testing.assert_array_equal(tracker.finish(smoothed), uncross_lids(smoothed))


def test_finish_reads_the_last_frames_tracked_and_only_uncrosses_without_them():
    frames = [eye_image(a)[0] for a in (0.0, 0.35)]
    _, loose = eye_image(0.0)
    tracker = LidTracker(FixedEyes())
    for f in frames:  # an earlier track (never finished, as without smoothing), then this one
        tracker(f)
    tracker(frames[1])
    tracker(frames[0])
    track = np.stack([loose, loose])
    out = tracker.finish(track)
    np.testing.assert_array_equal(out[0], track[0])  # the open frame: not closed
    assert gap(out[1]) < 0.05  # the shut one
    assert tracker._closed == []
    np.testing.assert_array_equal(tracker.finish(track), uncross_lids(track))  # nothing left


def test_extra_points_are_kept():
    frame, points = eye_image(0.0)
    more = np.vstack([points, [[5.0, 6.0], [7.0, 8.0]]])
    out = correct_lids(frame, more)
    assert out.shape == (70, 2) and out[68:].tolist() == [[5.0, 6.0], [7.0, 8.0]]


# ------------------------------------------------------------------ bad input
def test_bad_frames_and_points_are_refused():
    frame, points = eye_image(0.2)
    with pytest.raises(InputError, match="RGB uint8 array, got float64"):
        correct_lids(frame.astype(float), points)
    with pytest.raises(InputError, match=r"shape \(H, W, 3\), got \(100, 140\)"):
        correct_lids(frame[..., 0], points)
    with pytest.raises(InputError, match=r"68 points .* got shape \(40, 2\)"):
        correct_lids(frame, points[:40])
    bad = points.copy()
    bad[44, 1] = np.nan
    with pytest.raises(InputError, match="eye point 44 is not a finite number"):
        eye_apertures(frame, bad)
    with pytest.raises(InputError, match="eye point 44 is not a finite number"):
        eye_reflections(frame, bad)
    with pytest.raises(InputError, match=r"68 points .* to correct the lids, got shape \(47, 2\)"):
        eye_reflections(frame, points[:47])


def face(eye: np.ndarray = LOOSE_EYE) -> np.ndarray:
    """68 points on a 9-column grid (a face 80 px across) with both eyes ``eye``, 70 px apart."""
    p = np.stack([np.arange(68) % 9 * 10.0, np.arange(68) // 9 * 10.0], axis=1)
    p[36:42], p[42:48] = eye, eye + np.array([70.0, 0.0])
    return p


def test_point_files_with_degenerate_eyes_are_refused():
    check_eye_shapes(face())  # a proper face passes
    check_eye_shapes(np.stack([face(), np.full((68, 2), np.nan)]))  # a frame without a face
    swapped = face()
    swapped[[42, 45]] = swapped[[45, 42]]
    with pytest.raises(
        InputError, match=r"^d.npz: frame 7: the left eye's corners 42 and 45 are swapped \(45"
    ):
        check_eye_shapes(np.stack([face(), swapped]), path="d.npz", frames=np.array([6, 7]))
    squashed = face()
    squashed[36:42] = squashed[36]
    with pytest.raises(InputError, match=r"frame 0: the right eye's corners 36 and 39 are 0.0 px"):
        check_eye_shapes(squashed)
    same = face()
    same[42:48] = same[36:42]
    with pytest.raises(InputError, match="eyes 36-41 and 42-47 lie on top of each other"):
        check_eye_shapes(same)
    with pytest.raises(InputError, match=r"all 68 points lie at \(3.0, 4.0\)"):
        check_eye_shapes(np.tile([3.0, 4.0], (68, 1)))
    check_eye_shapes(np.stack([face(), swapped]), found=np.array([True, False]))  # not a face
    with pytest.raises(InputError, match=r"x.csv: need dlib's 68 points .* got shape \(5, 40, 2\)"):
        check_eye_shapes(np.zeros((5, 40, 2)), path="x.csv")


def test_lid_tracker_needs_dlib68():
    class Other:
        scheme_name, n_points = "dlib68_iris", 70

    with pytest.raises(InputError, match="needs dlib's 68 points, not the dlib68_iris"):
        LidTracker(Other())


def test_gaze_tracker_puts_the_lids_under_the_irises():
    dlib = DlibTracker()
    tracker = gaze_tracker(dlib, gaze=True, lids=True)
    assert isinstance(tracker, IrisTracker) and tracker.base.base is dlib
    assert isinstance(tracker.base, LidTracker)
    assert isinstance(gaze_tracker(dlib, lids=True), LidTracker)
    assert gaze_tracker(dlib, lids=False) is dlib

    class Fake:  # not dlib's predictor: its points are its own
        scheme_name, n_points = "dlib68", 68

    fake = Fake()
    assert gaze_tracker(fake, lids=True) is fake


# ------------------------------------------------------------------ a real clip
#: man-mouth (a decide clip of benchmarks/lids.py): frames where MediaPipe's face mesh
#: has both eyes below 0.35 of their median opening (shut), and frames with open eyes.
MAN_MOUTH_SHUT = (94, 95, 96, 186, 187)
MAN_MOUTH_OPEN = (0, 40, 120, 200)


#: woman-frown (a confirm clip): frames where she looks down with lowered lids, her left
#: eye a slit of dark iris (MediaPipe's opening 0.20-0.21 of the eye width, dlib's about
#: the same) that shows no iris or sclera edge but a catchlight (/tmp PNGs in the report).
WOMAN_FROWN_LOWERED = (66, 72, 79, 90)


def tracked(clip: str, frames: tuple[int, ...]) -> dict:
    """{frame: (RGB frame, dlib's points)} of a shared clip, each frame tracked on its own."""
    from facedetail.io import open_source

    source = open_source(clip_path(clip))
    tracker, out = DlibTracker(), {}
    for k, frame in zip(frames, source.read(list(frames)), strict=True):
        tracker.reset()  # each frame on its own, as the measurement in benchmarks/lids.py
        out[k] = (frame, tracker(frame))
    return out


@pytest.fixture(scope="module")
def man_mouth():
    return tracked("man-mouth", MAN_MOUTH_SHUT + MAN_MOUTH_OPEN)


def test_real_shut_eyes_come_out_shut(man_mouth):
    open_gaps = np.array([[gap_of(man_mouth[k][1], e) for e in (36, 42)] for k in MAN_MOUTH_OPEN])
    for k in MAN_MOUTH_SHUT:
        frame, points = man_mouth[k]
        out = correct_lids(frame, points)
        for eye, first in enumerate((36, 42)):
            shut = gap_of(out, first) / np.median(open_gaps[:, eye])
            assert shut < 0.2, (k, first, shut)
            assert gap_of(points, first) / np.median(open_gaps[:, eye]) > 0.35  # dlib's own


def test_real_short_blinks_stay_shut_when_smoothed():
    # man-mouth's blinks last 2-4 frames: smoothed, the corrected lids kept up to 0.27 of
    # the open gap; kept to the correction, they stay below 0.2 (as each frame on its own).
    from facedetail.io import open_source

    source = open_source(clip_path("man-mouth"))
    for span in (range(86, 104), range(178, 196)):
        frames = source.read(list(span))
        points, found = track_frames(frames, LidTracker(DlibTracker()), smooth=DEFAULT_SMOOTH)
        assert found.all()
        for first in (36, 42):
            opened = np.median([gap_of(p, first) for p in points[:6]])
            for k in (k for k in MAN_MOUTH_SHUT if k in span):
                assert gap_of(points[span.index(k)], first) / opened < 0.2, (k, first)


def test_real_open_eyes_stay_open(man_mouth):
    for k in MAN_MOUTH_OPEN:
        frame, points = man_mouth[k]
        np.testing.assert_array_equal(correct_lids(frame, points), points)


def test_real_lowered_eyes_with_a_catchlight_keep_dlibs_lids():
    for k, (frame, points) in tracked("woman-frown", WOMAN_FROWN_LOWERED).items():
        # The rows alone read the left eye shut ...
        assert APERTURE_SCALE * eye_apertures(frame, points)[1] < 0.2 * gap_of(points, 42), k
        # ... its catchlight says it is open, and dlib's lids stay.
        assert eye_reflections(frame, points)[1] > REFLECTION_THRESHOLD + REFLECTION_SOFTNESS / 2
        np.testing.assert_array_equal(correct_lids(frame, points)[42:48], points[42:48])


def gap_of(points: np.ndarray, first: int) -> float:
    """Lid gap across the corner line over the eye width, for an eye at any roll."""
    p = points[first : first + 6]
    along = (p[3] - p[0]) / np.linalg.norm(p[3] - p[0])
    across = np.array([-along[1], along[0]])
    return float(
        ((p[5] - p[1]) @ across + (p[4] - p[2]) @ across) / 2 / np.linalg.norm(p[3] - p[0])
    )
