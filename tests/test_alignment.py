import numpy as np
import pytest

from facedetail.alignment import (
    TextureFlow,
    align_prototypes,
    apply_affine,
    face_mask,
    fit_similarity,
    normalize_tone,
    residual_flow,
    rgb_to_ycc,
    texture_weight,
    warp_to_reference,
    ycc_to_rgb,
)
from facedetail.landmarks import scheme_for


def test_similarity_is_recovered():
    rng = np.random.default_rng(0)
    src = rng.random((11, 2)) * 100
    angle, scale, shift = 0.2, 1.3, np.array([5.0, -7.0])
    c, s = np.cos(angle) * scale, np.sin(angle) * scale
    matrix = np.array([[c, -s, shift[0]], [s, c, shift[1]]])
    dst = apply_affine(matrix, src)
    np.testing.assert_allclose(fit_similarity(src, dst), matrix, atol=1e-10)


def test_the_similarity_kernel_is_numpys_least_squares():
    # The oracle: [c, s, tx, ty] minimising |[x -y 1 0; y x 0 1] a - dst| by lstsq.
    rng = np.random.default_rng(9)
    for n in (2, 3, 11, 30):
        src, dst = rng.random((n, 2)) * 300, rng.random((n, 2)) * 300
        a = np.zeros((2 * n, 4))
        a[0::2] = np.c_[src[:, 0], -src[:, 1], np.ones(n), np.zeros(n)]
        a[1::2] = np.c_[src[:, 1], src[:, 0], np.zeros(n), np.ones(n)]
        c, s, tx, ty = np.linalg.lstsq(a, dst.reshape(-1), rcond=None)[0]
        want = [[c, -s, tx], [s, c, ty]]
        np.testing.assert_allclose(fit_similarity(src, dst), want, rtol=0, atol=1e-9)


def test_similarities_of_a_track_are_one_call_equal_to_frame_by_frame():
    rng = np.random.default_rng(4)
    src, dst = rng.random((6, 9, 2)) * 100, rng.random((9, 2)) * 100
    frames = np.stack([fit_similarity(p, dst) for p in src])
    # Bit for bit, whatever the leading axes (numpy's own sums reorder with them: a plan's
    # weights at lambda 0 then missed synthesize's by 1e-7).
    np.testing.assert_array_equal(fit_similarity(src, dst), frames)
    eleven = rng.random((216, 11, 2)) * 300  # man-mouth's stable points: reordered by numpy
    np.testing.assert_array_equal(
        fit_similarity(eleven, eleven[0]),
        np.stack([fit_similarity(p, eleven[0]) for p in eleven]),
    )
    with pytest.raises(ValueError, match="point sets differ"):
        fit_similarity(src[0, :1], dst)  # one point against nine: no silent broadcast
    both = fit_similarity(src, src[::-1])  # each frame to its own destination
    np.testing.assert_allclose(both[2], fit_similarity(src[2], src[3]), rtol=0, atol=1e-12)
    moved = apply_affine(frames, src)  # one matrix per frame, applied per frame
    for t in range(6):
        np.testing.assert_array_equal(moved[t], apply_affine(frames[t], src[t]))
    # Points on their destination give the identity exactly (the studio's unmoved stable
    # points must not shift the head by 1e-14 px: a tie between prototypes then flips).
    for pts in (src[0], eleven[5], eleven[:3]):
        eye = np.broadcast_to([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], (*pts.shape[:-2], 2, 3))
        np.testing.assert_array_equal(fit_similarity(pts, pts), eye)
    # All points in one place: no scale to fit, the identity turn and a shift.
    same = fit_similarity(np.ones((2, 3, 2)), np.zeros((3, 2)))
    np.testing.assert_array_equal(same, [[[1, 0, -1], [0, 1, -1]]] * 2)


def test_colour_round_trip():
    rgb = np.random.default_rng(1).random((8, 9, 3)).astype(np.float32)
    np.testing.assert_allclose(ycc_to_rgb(rgb_to_ycc(rgb)), rgb, atol=1e-6)
    grey = np.full((2, 2, 3), 0.4, np.float32)
    np.testing.assert_allclose(rgb_to_ycc(grey)[..., 1:], 0.5, atol=1e-7)


def _textured_frame(shape=(120, 100), seed=0):
    rng = np.random.default_rng(seed)
    from scipy import ndimage

    img = ndimage.gaussian_filter(rng.random((*shape, 3)), (2, 2, 0))
    img = (img - img.min()) / (img.max() - img.min())
    return (img * 255).astype(np.uint8)


def test_a_translated_frame_is_aligned_back_with_one_resampling():
    """Pose removal + field warp of a shifted copy reproduce the original."""
    frame = _textured_frame()
    scheme = scheme_for(12)
    rng = np.random.default_rng(2)
    pts = rng.uniform(30, 70, (12, 2))
    shift = np.array([4.0, -3.0])
    moved = np.roll(frame, (-3, 4), axis=(0, 1))  # content moves by +4 in x, -3 in y
    sim = fit_similarity(pts + shift, pts)
    box = (0, 0, frame.shape[1], frame.shape[0])
    image, disp = warp_to_reference(moved, pts, pts, scheme.segments(pts), sim, box)
    inner = (slice(10, -10), slice(10, -10))
    np.testing.assert_allclose(image[inner], frame[inner] / 255.0, atol=2e-3)
    np.testing.assert_allclose(disp[inner], 0.0, atol=1e-3)


def test_tone_match_undoes_an_exposure_change():
    rng = np.random.default_rng(3)
    neutral = rng.uniform(0.3, 0.8, (40, 40))
    skin = np.zeros((40, 40), bool)
    skin[5:35, 5:35] = True
    luma = np.stack([neutral, neutral * 0.8, neutral * 1.1])
    out = normalize_tone(luma, skin, "match")
    np.testing.assert_allclose(out, np.stack([neutral] * 3), rtol=1e-5)
    eq = normalize_tone(luma, skin, "equalize")
    assert eq.min() >= 0 and eq.max() <= 1
    # Equalization is monotonic and maps the skin to a near-uniform histogram.
    order = np.argsort(luma[1][skin])
    assert np.all(np.diff(eq[1][skin][order]) >= -1e-6)
    assert abs(np.median(eq[1][skin]) - 0.5) < 0.02
    np.testing.assert_allclose(normalize_tone(luma, skin, "none"), luma, rtol=1e-6)
    with pytest.raises(ValueError, match="tone method must be one of"):
        normalize_tone(luma, skin, "histogram")


# ------------------------------------------------------------------ texture alignment
def _texture(shape=(128, 128), seed=5) -> np.ndarray:
    """Fine random texture, luminance 0..1 (pores rather than shading)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 1.2)
    return (img - img.min()) / (img.max() - img.min())


def _shifted(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """``img`` sampled at ``x - (dx, dy)``: its content moved by (dx, dy), bicubic."""
    import cv2

    h, w = img.shape[:2]
    m = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def test_residual_flow_recovers_a_subpixel_texture_shift():
    fixed = _texture()
    moving = _shifted(fixed, 1.3, -0.6)  # moving(x + (1.3, -0.6)) = fixed(x)
    weight = np.ones(fixed.shape, np.float32)
    settings = TextureFlow(max_shift=0.05)
    flow = residual_flow(moving, fixed, weight, settings, size=128.0)
    inner = flow[24:-24, 24:-24].reshape(-1, 2)
    np.testing.assert_allclose(np.median(inner, axis=0), [1.3, -0.6], atol=0.1)


def test_residual_flow_is_zero_where_not_allowed_and_limited_elsewhere():
    fixed = _texture()
    moving = _shifted(fixed, 3.0, 0.0)
    weight = np.ones(fixed.shape, np.float32)
    weight[:, :40] = 0.0
    flow = residual_flow(moving, fixed, weight, TextureFlow(max_shift=0.01), size=128.0)
    assert np.all(flow[:, :40] == 0.0)
    mag = np.linalg.norm(flow, axis=-1)
    assert mag.max() <= 1.28 + 1e-5  # 1 % of a 128 px face
    assert np.median(mag[24:-24, 64:-24]) > 1.2  # and it does reach the limit there


def test_residual_flow_without_any_allowed_pixel_is_zero():
    fixed = _texture((40, 40))
    flow = residual_flow(_shifted(fixed, 1, 0), fixed, np.zeros((40, 40), np.float32))
    assert flow.shape == (40, 40, 2) and not flow.any()


def test_texture_weight_spares_eyes_brows_lips_and_moving_skin():
    import cv2

    from facedetail.synthetic import synthetic_clip

    _, points, _ = synthetic_clip(2, 256, seed=0)
    scheme = scheme_for(68)
    ref = scheme.extend(points[0])
    shape = (256, 256)
    weight = texture_weight(shape, scheme, ref)
    assert weight.min() >= 0 and weight.max() <= 1
    for idx in (range(36, 48), range(17, 27), range(48, 68)):  # eyes, brows, lips
        on = np.round(ref[list(idx)]).astype(int)
        assert np.all(weight[on[:, 1], on[:, 0]] == 0)
    cheek = np.round((ref[41] + ref[31] + ref[3]) / 3).astype(int)
    assert weight[cheek[1], cheek[0]] > 0.9
    outside = ~cv2.dilate(face_mask(shape, scheme, ref).astype(np.uint8), np.ones((3, 3))).astype(
        bool
    )
    assert np.all(weight[outside] == 0)
    motion = np.zeros(shape)
    motion[:, 128:] = 100.0  # the right half moves with the expression
    moving = texture_weight(shape, scheme, ref, motion)
    assert np.all(moving[:, 128:] == 0)
    np.testing.assert_array_equal(moving[:, :128], weight[:, :128])


def test_a_flow_is_composed_into_the_one_resampling():
    """Warping with a flow equals one bicubic remap of the frame at the composed positions."""
    import cv2

    frame = _textured_frame((90, 100))
    scheme = scheme_for(12)
    pts = np.random.default_rng(4).uniform(25, 65, (12, 2))
    shift = np.array([0.5, 0.25], np.float32)  # half a pixel off: samples fall between
    sim = fit_similarity(pts + shift, pts)
    box = (0, 0, 100, 90)
    yy, xx = np.mgrid[0:90, 0:100].astype(np.float32)
    flow = np.stack([0.7 + 0.3 * np.sin(xx / 15), -0.4 + 0.0 * yy], axis=-1).astype(np.float32)
    image, disp = warp_to_reference(frame, pts, pts, scheme.segments(pts), sim, box, flow=flow)
    direct = cv2.remap(
        frame.astype(np.float32) / 255,
        xx + flow[..., 0] + shift[0],
        yy + flow[..., 1] + shift[1],
        cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REPLICATE,
    )
    inner = (slice(8, -8), slice(8, -8))
    once = np.abs(image - np.clip(direct, 0, 1))[inner]
    # Resampling the warped image again would blur it: that is what composing avoids.
    plain, _ = warp_to_reference(frame, pts, pts, scheme.segments(pts), sim, box)
    twice = cv2.remap(plain, xx + flow[..., 0], yy + flow[..., 1], cv2.INTER_CUBIC)
    assert once.max() < 4e-3
    assert np.abs(twice - np.clip(direct, 0, 1))[inner].mean() > 4 * once.mean()
    # The displacement is the control-point warp's (the expression), without the flow.
    np.testing.assert_allclose(disp[inner], 0.0, atol=1e-3)


def test_align_prototypes_registers_a_shifted_texture_and_keeps_the_features():
    from facedetail.synthetic import synthetic_clip

    frames, points, _ = synthetic_clip(3, 256, seed=0)
    scheme = scheme_for(68)
    neutral = frames[0]
    # A "prototype" whose skin texture lies 1.5 px right of where its points say: the same
    # frame, content shifted, points kept.  A third one is the neutral again.
    moved = np.clip(_shifted(neutral.astype(np.float32), 1.5, 0.0), 0, 255).astype(np.uint8)
    protos = [neutral, moved, neutral.copy()]
    pts = np.stack([points[0]] * 3)
    plain = align_prototypes(protos, pts, scheme)
    flowed = align_prototypes(protos, pts, scheme, texture="flow")
    assert plain.texture_flow is None
    flow = flowed.texture_flow
    assert not flow[0].any()  # the neutral is the target
    np.testing.assert_array_equal(flowed.images[0], plain.images[0])
    np.testing.assert_array_equal(flowed.displacement, plain.displacement)
    ref = plain.reference
    shape = plain.images.shape[1:3]
    weight = texture_weight(shape, scheme, ref)
    still = weight > 0.99
    assert still.sum() > 2000
    np.testing.assert_allclose(np.median(flow[1][still], axis=0), [1.5, 0.0], atol=0.25)
    y = [rgb_to_ycc(al.images[1])[..., 0] for al in (plain, flowed)]
    y0 = rgb_to_ycc(plain.images[0])[..., 0]
    err_before = np.abs(y[0] - y0)[still].mean()
    err_after = np.abs(y[1] - y0)[still].mean()
    assert err_after < 0.5 * err_before
    # The features are where the points say: not moved at all.
    lips = np.zeros(shape, bool)
    lips[weight == 0] = True
    lips &= face_mask(shape, scheme, ref)
    np.testing.assert_array_equal(flowed.images[1][lips], plain.images[1][lips])
    with pytest.raises(ValueError, match="texture must be one of"):
        align_prototypes(protos, pts, scheme, texture="dense")


def test_on_real_frames_the_flow_brings_still_skin_closer_to_the_neutral(small_model, short_clip):
    """On a real clip the fine texture of still skin differs less from the neutral's after."""
    import cv2

    from facedetail.io import open_source

    m = small_model
    frames = open_source(short_clip).read(list(m.prototype_frames))
    plain = align_prototypes(frames, m.points, m.scheme)
    flowed = align_prototypes(frames, m.points, m.scheme, texture="flow")
    shape = plain.images.shape[1:3]

    def fine(img):
        y = rgb_to_ycc(img)[..., 0]
        return y - cv2.GaussianBlur(y, (0, 0), 4.0)

    before, after = [], []
    for i in range(1, len(frames)):
        motion = np.linalg.norm(plain.displacement[i] - plain.displacement[0], axis=-1)
        still = texture_weight(shape, m.scheme, plain.reference, motion) > 0.9
        target = fine(plain.images[0])[still]
        before.append(np.abs(fine(plain.images[i])[still] - target).mean())
        after.append(np.abs(fine(flowed.images[i])[still] - target).mean())
    assert np.mean(after) < np.mean(before)
    # and the lips are exactly as the control-point warp put them
    lips = np.zeros(shape, np.uint8)
    cv2.fillPoly(lips, [np.round(plain.reference[48:60]).astype(np.int32)], 1)
    np.testing.assert_array_equal(flowed.images[:, lips > 0], plain.images[:, lips > 0])


def test_the_polynomial_flow_follows_a_global_stretch_and_ignores_a_local_dent():
    """degree=2: a texture stretched over the whole face is followed, a local bulge is not."""
    import cv2

    fixed = _texture((128, 128))
    yy, xx = np.mgrid[0:128, 0:128].astype(np.float32)
    stretch = np.stack([0.01 * (xx - 64), 0.015 * (yy - 64)], axis=-1)  # up to ~1 px
    dent = np.zeros_like(stretch)
    bump = np.exp(-((xx - 90) ** 2 + (yy - 40) ** 2) / (2 * 6.0**2))
    dent[..., 0] = 2.5 * bump  # a local 2.5 px push: what an expression does
    total = stretch + dent
    # moving(x + total(x)) = fixed(x), to first order: sample fixed at x - total(x)
    moving = cv2.remap(fixed, xx - total[..., 0], yy - total[..., 1], cv2.INTER_CUBIC)
    weight = np.ones(fixed.shape, np.float32)
    flow = residual_flow(moving, fixed, weight, TextureFlow(degree=2, max_shift=0.05), 128.0)
    inner = (slice(16, -16), slice(16, -16))
    err = np.linalg.norm(flow - stretch, axis=-1)
    assert np.median(err[inner]) < 0.15
    assert err[40, 90] < 0.6  # the dent is not followed (it is 2.5 px there)
    assert np.linalg.norm(flow[40, 90] - total[40, 90]) > 1.8
