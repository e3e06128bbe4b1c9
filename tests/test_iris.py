"""Iris centres: drawn eyes with known subpixel irises, shut eyes, bad input, a real frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import clip_path

from facedetail.errors import InputError
from facedetail.tracking._iris import IRIS_RADIUS, iris_centres, iris_track, measure_irises

#: A wide-open eye 48 px from corner to corner, in dlib's order (36: outer corner, image
#: left; 37, 38 upper lid; 39: inner corner; 40, 41 lower lid).
OPEN_EYE = np.array([(30, 40), (42, 28), (66, 28), (78, 40), (66, 52), (42, 52)], float)
SKIN, SCLERA, IRIS = 170, 235, 60
SUPER = 8  # supersampling of the drawings: edges are anti-aliased, centres subpixel


def draw_eye(
    eye: np.ndarray,
    centre: tuple[float, float] | None,
    radius: float,
    size: tuple[int, int] = (80, 110),
    highlight: tuple[float, float] | None = None,
    frame: np.ndarray | None = None,
) -> np.ndarray:
    """An RGB frame with a sclera polygon ``eye`` holding a dark disc (cut by the lids).

    Drawn at SUPER times the size and reduced by area averaging, so a pixel's value is
    the covered fraction; pixel centres sit at integers, like the detector's coordinates.
    """
    h, w = size
    big = np.full((h * SUPER, w * SUPER), float(SKIN)) if frame is None else None
    if frame is not None:
        big = cv2.resize(
            frame[..., 0].astype(float), (w * SUPER, h * SUPER), interpolation=cv2.INTER_NEAREST
        )
    at = lambda p: np.round((np.asarray(p) + 0.5) * SUPER * 16 - 8).astype(np.int32)  # noqa: E731
    inside = np.zeros(big.shape, np.uint8)
    cv2.fillPoly(inside, [at(eye)], 1, shift=4)
    big[inside > 0] = SCLERA
    if centre is not None:
        disc = np.zeros(big.shape, np.uint8)
        cv2.circle(disc, tuple(at(centre)), round(radius * SUPER * 16), 1, -1, shift=4)
        big[(disc > 0) & (inside > 0)] = IRIS
    if highlight is not None:
        spot = np.zeros(big.shape, np.uint8)
        cv2.circle(spot, tuple(at(highlight)), round(1.2 * SUPER * 16), 1, -1, shift=4)
        big[spot > 0] = 255
    small = cv2.resize(big.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    return np.repeat(np.round(small).astype(np.uint8)[..., None], 3, axis=2)


def points_with(right: np.ndarray, left: np.ndarray) -> np.ndarray:
    """68 dlib points whose eye contours are ``right`` (36-41) and ``left`` (42-47)."""
    points = np.zeros((68, 2))
    points[36:42], points[42:48] = right, left
    return points


@pytest.mark.parametrize("centre", [(54.3, 40.2), (51.7, 39.6), (56.25, 41.4)])
@pytest.mark.parametrize("radius_fraction", [IRIS_RADIUS, 0.21])
def test_a_drawn_iris_is_found_within_a_fifth_of_a_pixel(centre, radius_fraction):
    # A whole iris inside the eye, of the assumed size or 12 % smaller (irises differ):
    # the mean shift ends on the disc's centre.
    frame = draw_eye(OPEN_EYE, centre, radius_fraction * 48)
    centres, visible = iris_centres(frame, points_with(OPEN_EYE, OPEN_EYE))
    assert visible.all()
    np.testing.assert_allclose(centres[0], centre, atol=0.2)
    np.testing.assert_allclose(centres[1], centre, atol=0.2)


def test_a_reflection_in_the_iris_does_not_move_its_centre():
    centre = (53.6, 40.3)
    frame = draw_eye(OPEN_EYE, centre, IRIS_RADIUS * 48, highlight=(58.0, 36.5))
    centres, visible = iris_centres(frame, points_with(OPEN_EYE, OPEN_EYE))
    assert visible.all()
    np.testing.assert_allclose(centres[0], centre, atol=0.2)


def test_a_rolled_eye_is_found_as_well():
    # The whole drawing turned by 20 degrees about the eye's middle (head roll).
    theta = np.deg2rad(20.0)
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    mid = np.array([54.0, 40.0])
    eye = (OPEN_EYE - mid) @ rot.T + mid
    centre = (np.array([55.4, 40.7]) - mid) @ rot.T + mid
    frame = draw_eye(eye, tuple(centre), IRIS_RADIUS * 48)
    centres, visible = iris_centres(frame, points_with(eye, eye))
    assert visible.all()
    np.testing.assert_allclose(centres[0], centre, atol=0.2)


def test_an_iris_cut_by_the_lids_gives_the_centre_of_its_visible_part():
    # Lids 18 px apart over a 23 px iris, the lower lid hiding more: the detector sees the
    # visible part only, so it finds that part's centroid (the reference: the drawing's
    # darkness-weighted centroid), which lies about a pixel above the circle's centre.
    eye = np.array([(30, 40), (42, 31), (66, 31), (78, 40), (66, 49), (42, 49)], float)
    centre = (52.4, 41.8)
    frame = draw_eye(eye, centre, IRIS_RADIUS * 48)
    dark = np.clip((SCLERA - frame[..., 0].astype(float)) / (SCLERA - IRIS), 0, 1)
    dark[frame[..., 0] >= SKIN - 5] = 0  # the skin is darker than the sclera too
    yy, xx = np.mgrid[: frame.shape[0], : frame.shape[1]]
    visible_part = np.array([(dark * xx).sum(), (dark * yy).sum()]) / dark.sum()
    centres, visible = iris_centres(frame, points_with(eye, eye))
    assert visible.all()
    np.testing.assert_allclose(centres[0], visible_part, atol=0.3)
    assert 0.5 < centre[1] - centres[0, 1] < 1.5


def test_the_right_eye_comes_first():
    right = OPEN_EYE
    frame = draw_eye(right, (50.5, 40.0), IRIS_RADIUS * 48, size=(80, 220))
    left = OPEN_EYE + np.array([100.0, 0.0])
    frame = draw_eye(left, (160.0, 40.5), IRIS_RADIUS * 48, size=(80, 220), frame=frame)
    centres, visible = iris_centres(frame, points_with(right, left))
    assert visible.all()
    np.testing.assert_allclose(centres, [(50.5, 40.0), (160.0, 40.5)], atol=0.2)


def test_a_shut_eye_has_no_iris():
    # The lids 3 px apart: whatever is dark between them, no iris fits.
    shut = np.array([(30, 40), (42, 38.5), (66, 38.5), (78, 40), (66, 41.5), (42, 41.5)])
    frame = draw_eye(shut, (54.0, 40.0), IRIS_RADIUS * 48)
    right, left = measure_irises(frame, points_with(shut, shut))
    assert not right.visible and not left.visible
    assert np.isnan(right.centre).all() and right.cover < 0.34


def test_a_flat_patch_has_no_iris():
    frame = np.full((80, 110, 3), 150, np.uint8)
    centres, visible = iris_centres(frame, points_with(OPEN_EYE, OPEN_EYE))
    assert not visible.any() and np.isnan(centres).all()


def test_an_eye_without_iris_is_not_visible():
    # An open eye of bare sclera: nothing darker than the rest.
    frame = draw_eye(OPEN_EYE, None, 0.0)
    _, visible = iris_centres(frame, points_with(OPEN_EYE, OPEN_EYE))
    assert not visible.any()


def test_bad_input_is_refused():
    frame = draw_eye(OPEN_EYE, (54.0, 40.0), IRIS_RADIUS * 48)
    points = points_with(OPEN_EYE, OPEN_EYE)
    with pytest.raises(InputError, match="RGB uint8 array, got float64"):
        iris_centres(frame.astype(float), points)
    with pytest.raises(InputError, match=r"shape \(H, W, 3\), got \(80, 110\)"):
        iris_centres(frame[..., 0], points)
    with pytest.raises(InputError, match=r"need dlib's 68 points.*got shape \(12, 2\)"):
        iris_centres(frame, points[36:48])
    bad = points.copy()
    bad[44] = np.nan
    with pytest.raises(InputError, match="eye point 44 is not a finite number"):
        iris_centres(frame, bad)
    bad = points.copy()
    bad[39] = (120.0, 40.0)
    outside = r"eye point 39 at \(120.0, 40.0\) lies outside the 110x80 frame"
    with pytest.raises(InputError, match=outside):
        iris_centres(frame, bad)


def test_a_track_skips_frames_without_a_face_and_names_bad_frames():
    frame = draw_eye(OPEN_EYE, (54.3, 40.2), IRIS_RADIUS * 48)
    points = np.stack([points_with(OPEN_EYE, OPEN_EYE)] * 3)
    points[1] = np.nan
    centres, visible = iris_track([frame] * 3, points)
    assert visible.tolist() == [[True, True], [False, False], [True, True]]
    assert np.isnan(centres[1]).all()
    np.testing.assert_allclose(centres[2, 0], (54.3, 40.2), atol=0.2)
    with pytest.raises(InputError, match="2 frames for 3 rows of points"):
        iris_track([frame] * 2, points)
    points[2, 40] = (-5.0, 40.0)
    with pytest.raises(InputError, match="frame 2: eye point 40"):
        iris_track([frame] * 3, points)


# MediaPipe 0.10.21 face mesh (refine_landmarks=True, static_image_mode=True, run by
# benchmarks/_mediapipe_tracker.py) on frames of woman-eyes.mp4 decoded by
# facedetail.io.open_source: iris centres 468 (subject's right) and 473, minus 0.5 px
# (MediaPipe puts pixel edges at integers).  Frame 125 is where MediaPipe's irises lie
# furthest to one side of the eye corners (benchmarks/iris_accuracy.py), 0 the first
# frame, 74 the one with both eyes most shut (lid gap 0.10 and 0.09 iris diameters).
MEDIAPIPE_IRISES = {
    0: [(182.72, 220.79), (285.59, 224.24)],
    125: [(180.14, 228.39), (283.28, 230.25)],
}
#: Agreement asked of an open eye: 3 px, 0.15 of the iris diameter (about 20 px here);
#: benchmarks/iris_accuracy.py measures a 90th percentile of 2.2-2.4 px on this clip.
TOLERANCE_PX = 3.0


@pytest.fixture(scope="module")
def woman_eyes_frames():
    from facedetail.io import open_source
    from facedetail.tracking import DlibTracker

    source = open_source(clip_path("woman-eyes"))
    out = {}
    for k in (0, 74, 125):
        frame = source.read([k])[0]
        tracker = DlibTracker()
        out[k] = (frame, tracker(frame))
    return out


@pytest.mark.parametrize("frame_index", sorted(MEDIAPIPE_IRISES))
def test_real_open_eyes_agree_with_mediapipe(woman_eyes_frames, frame_index):
    frame, points = woman_eyes_frames[frame_index]
    centres, visible = iris_centres(frame, points)
    assert visible.all()
    error = np.linalg.norm(centres - np.array(MEDIAPIPE_IRISES[frame_index]), axis=1)
    assert (error < TOLERANCE_PX).all(), error


def test_a_real_shut_right_eye_has_no_iris(woman_eyes_frames):
    frame, points = woman_eyes_frames[74]
    _, visible = iris_centres(frame, points)
    assert not visible[0]


@pytest.mark.xfail(
    strict=True,
    reason="known weakness: dlib leaves this shut eye's outline open enough (and its lash "
    "line dark enough) to pass for an iris",
)
def test_a_real_shut_left_eye_has_no_iris(woman_eyes_frames):
    frame, points = woman_eyes_frames[74]
    _, visible = iris_centres(frame, points)
    assert not visible[1]


# ------------------------------------------------------------------ irises as control points
from facedetail.tracking._iris import (  # noqa: E402
    GAZE_U_RANGE,
    GAZE_V_RANGE,
    IrisTracker,
    eye_coordinates,
    from_eye_coordinates,
    keep_irises_inside,
    place_irises,
)

#: A level eye 9 px wide: lids 2 px above and below the corner line at a third and two thirds.
LEVEL_EYE = np.array([[0, 0], [3, -2], [6, -2], [9, 0], [6, 2], [3, 2]], float)
LEFT_LEVEL_EYE = np.add(LEVEL_EYE, [20, 0])


def _rolled(eye: np.ndarray, angle: float, scale: float, shift) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return eye @ (scale * np.array([[c, s], [-s, c]])) + np.asarray(shift, float)


def test_eye_coordinates_are_corner_and_lid_fractions_and_invert():
    pts = points_with(LEVEL_EYE, LEFT_LEVEL_EYE)
    # the middle of the upper lid's flat part, a point on the lower lid, the eye's centre
    irises = np.array([[4.5, -2.0], [26.0, 2.0]])
    np.testing.assert_allclose(eye_coordinates(pts, irises), [[0.5, 0.0], [6 / 9, 1.0]])
    rng = np.random.default_rng(3)
    for _ in range(5):  # any roll, size and place: the coordinates go there and back
        right = _rolled(LEVEL_EYE, rng.uniform(-0.5, 0.5), rng.uniform(1, 4), rng.uniform(0, 50, 2))
        left = _rolled(LEVEL_EYE, rng.uniform(-0.5, 0.5), rng.uniform(1, 4), rng.uniform(0, 50, 2))
        pts = points_with(right, left)
        local = rng.uniform(0.1, 0.9, (2, 2))
        np.testing.assert_allclose(eye_coordinates(pts, from_eye_coordinates(pts, local)), local)
    # the same gaze in a rolled, larger eye is the same coordinates
    big = points_with(
        _rolled(LEVEL_EYE, 0.3, 3.0, (40, 40)), _rolled(LEVEL_EYE, 0.3, 3.0, (90, 40))
    )
    local = np.array([[0.3, 0.4], [0.3, 0.4]])
    np.testing.assert_allclose(eye_coordinates(big, from_eye_coordinates(big, local)), local)


def test_a_visible_iris_stays_and_one_under_a_lid_is_moved_inside():
    pts = points_with(LEVEL_EYE, LEFT_LEVEL_EYE)
    inside = np.array([[4.0, 0.5], [24.5, -0.3]])
    np.testing.assert_allclose(place_irises(pts, inside), inside)
    above = np.array([[4.0, -5.0], [30.0, 0.0]])  # over the upper lid; far to the inner corner
    local = eye_coordinates(pts, place_irises(pts, above))
    np.testing.assert_allclose(local[0], [4 / 9, GAZE_V_RANGE[0]])
    np.testing.assert_allclose(local[1], [GAZE_U_RANGE[1], 0.5])


def test_a_shut_eye_gets_the_middle_of_its_lid_line():
    open_right = LEVEL_EYE
    shut_left = np.add(LEVEL_EYE * [1, 0.05], [20, 1])  # lids 0.2 px apart
    pts = points_with(open_right, shut_left)
    centres = np.array([[4.0, 0.5], [np.nan, np.nan]])
    placed = place_irises(pts, centres, np.array([True, False]))
    np.testing.assert_allclose(placed[0], [4.0, 0.5])
    upper, lower = pts[43:45].mean(0), pts[46:48].mean(0)
    np.testing.assert_allclose(placed[1], (upper + lower) / 2, atol=1e-9)
    # a centre given for an eye flagged not visible is not used either
    placed2 = place_irises(pts, np.array([[4.0, 0.5], [21.0, 1.0]]), np.array([True, False]))
    np.testing.assert_allclose(placed2, placed)


def test_smoothing_cannot_leave_an_iris_over_a_lid():
    pts = np.concatenate([points_with(LEVEL_EYE, LEFT_LEVEL_EYE), [[4, -3], [24, 0.5]]])
    track = np.stack([pts, np.full_like(pts, np.nan)])
    out = keep_irises_inside(track)
    assert np.isnan(out[1]).all()
    np.testing.assert_array_equal(out[0, :68], pts[:68])
    np.testing.assert_allclose(out[0, 69], [24, 0.5])
    assert eye_coordinates(out[0, :68], out[0, 68:])[0, 1] == pytest.approx(GAZE_V_RANGE[0])


class _FixedTracker:
    """A 'dlib68' tracker that returns the same points for every frame (or None)."""

    scheme_name, n_points = "dlib68", 68

    def __init__(self, points):
        self.points = points

    def __call__(self, frame):
        return None if self.points is None else self.points.copy()

    def reset(self):
        pass


def test_the_iris_tracker_adds_the_two_irises_to_dlibs_points():
    left_eye = OPEN_EYE.copy()
    frame = draw_eye(OPEN_EYE, (58.0, 41.0), IRIS_RADIUS * 48, size=(80, 110))
    points = points_with(OPEN_EYE, left_eye)  # both outlines on the one drawn eye
    tracker = IrisTracker(_FixedTracker(points))
    assert (tracker.n_points, tracker.scheme_name) == (70, "dlib68_iris")
    out = tracker(frame)
    assert out.shape == (70, 2)
    np.testing.assert_array_equal(out[:68], points)
    np.testing.assert_allclose(out[68], (58.0, 41.0), atol=0.3)
    shut = draw_eye(OPEN_EYE, None, 0, size=(80, 110))  # no iris: the lid line's middle
    mid = (OPEN_EYE[1:3].mean(0) + OPEN_EYE[4:6].mean(0)) / 2
    np.testing.assert_allclose(tracker(shut)[68], mid, atol=1e-9)
    assert IrisTracker(_FixedTracker(None))(frame) is None
    with pytest.raises(InputError, match="gaze needs dlib's 68 points"):
        IrisTracker(IrisTracker(_FixedTracker(points)))


def test_a_drivers_gaze_moves_the_actors_irises_by_the_same_eye_fraction():
    from facedetail.tracking._iris import transfer_gaze

    # the driver: small eyes, looking straight (u 0.5), then 0.2 of the eye to the right
    drv_eye = points_with(LEVEL_EYE, LEFT_LEVEL_EYE)
    straight = from_eye_coordinates(drv_eye, np.full((2, 2), 0.5))
    aside = from_eye_coordinates(drv_eye, np.array([[0.7, 0.5], [0.7, 0.5]]))
    driver = np.stack([np.concatenate([drv_eye, straight]), np.concatenate([drv_eye, aside])])
    # the actor: eyes three times as wide, his neutral gaze a little to the left (u 0.45)
    act_eye = points_with(
        _rolled(LEVEL_EYE, 0.1, 3.0, (40, 40)), _rolled(LEVEL_EYE, 0.1, 3.0, (90, 40))
    )
    act_neutral = np.concatenate(
        [act_eye, from_eye_coordinates(act_eye, np.array([[0.45, 0.5], [0.45, 0.5]]))]
    )
    actor = np.stack([act_eye, act_eye])
    irises = transfer_gaze(driver, 0, actor, act_neutral)
    np.testing.assert_allclose(eye_coordinates(act_eye, irises[0]), [[0.45, 0.5]] * 2)
    np.testing.assert_allclose(eye_coordinates(act_eye, irises[1]), [[0.65, 0.5]] * 2)
    # the actor's eye shut in the target: the iris lies on his lid line
    shut = act_eye.copy()
    shut[[37, 38, 43, 44]] = shut[[41, 40, 47, 46]]
    on_lid = transfer_gaze(driver[:1], 0, shut[None], act_neutral)[0]
    lid = from_eye_coordinates(shut, np.array([[0.45, 0.0], [0.45, 1.0]]))  # both lids there
    np.testing.assert_allclose(on_lid, lid, atol=1e-9)
