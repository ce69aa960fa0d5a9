import numpy as np
import pytest

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.heatmaps.maps import (
    apply_affine,
    argmax_subpixel,
    compose_affine,
    crop_affine,
    flush_tiny,
    heatmap_affine,
    invert_affine,
    render_gaussians,
    resize_affine,
    sample_bilinear,
)
from mvpose_ros.errors import MvposeError


def _bilinear_reference(image, u, v, outside):
    """Textbook bilinear interpolation of one point, the map padded by `outside` all around."""
    H, W = image.shape
    padded = np.full((H + 4, W + 4), outside, dtype=np.float64)
    padded[2:-2, 2:-2] = image
    if not (-2 <= u <= W + 1 and -2 <= v <= H + 1):
        return outside
    x, y = u + 2, v + 2
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0
    return ((1 - fx) * (1 - fy) * padded[y0, x0] + fx * (1 - fy) * padded[y0, x0 + 1]
            + (1 - fx) * fy * padded[y0 + 1, x0] + fx * fy * padded[y0 + 1, x0 + 1])


def test_render_gaussians_peaks_shapes_and_missing_points():
    points = np.array([[[10.0, 20.0], [np.nan, 3.0], [31.0, 0.0]]])  # (1, 3, 2)
    maps = render_gaussians(points, width=40, height=30, sigma=2.0, amplitude=np.array([[1.0, 1.0, 0.5]]))
    assert maps.shape == (1, 3, 30, 40) and maps.dtype == np.float32
    assert maps[0, 0, 20, 10] == pytest.approx(1.0)
    assert np.unravel_index(np.argmax(maps[0, 0]), (30, 40)) == (20, 10)
    assert maps[0, 0, 20, 12] == pytest.approx(np.exp(-4 / 8), rel=1e-6)  # d = 2 px, sigma 2
    assert not np.any(maps[0, 1])  # NaN point -> zero map
    assert maps[0, 2].max() == pytest.approx(0.5)
    with pytest.raises(MvposeError, match="sigma"):
        render_gaussians(points, 40, 30, sigma=0.0)
    with pytest.raises(MvposeError, match="points"):
        render_gaussians(np.zeros((3, 3)), 40, 30, sigma=1.0)


def test_sample_bilinear_matches_a_textbook_reference_inside_border_and_outside():
    rng = np.random.default_rng(3)
    image = rng.random((7, 9)).astype(np.float32)
    uv = np.concatenate([rng.uniform(-3, 11, size=(300, 2)), [[0, 0], [8, 6], [-0.5, 3], [4, 6.5], [-1, 2]]])
    for outside in (0.0, 0.25):
        got = sample_bilinear(image, uv, outside=outside)
        want = [_bilinear_reference(image.astype(np.float64), u, v, outside) for u, v in uv]
        np.testing.assert_allclose(got, want, atol=2e-6)
    # Pixel centres give the pixel values exactly; half a pixel outside is the mean with `outside`.
    assert sample_bilinear(image, np.array([[3.0, 4.0]]))[0] == pytest.approx(image[4, 3], abs=1e-7)
    assert sample_bilinear(image, np.array([[-0.5, 2.0]]))[0] == pytest.approx(image[2, 0] / 2, abs=1e-6)


def test_sample_bilinear_broadcasts_points_over_joint_maps_and_keeps_nan():
    rng = np.random.default_rng(4)
    maps = rng.random((2, 5, 16, 16)).astype(np.float32)  # (V, J, H, W)
    uv = rng.uniform(0, 15, size=(2, 1, 30, 2))
    uv[1, 0, 7] = np.nan
    got = sample_bilinear(maps, uv)
    assert got.shape == (2, 5, 30)
    for v in range(2):
        for j in range(5):
            np.testing.assert_allclose(got[v, j], sample_bilinear(maps[v, j], uv[v, 0]), atol=1e-6, equal_nan=True)
    assert np.all(np.isnan(got[1, :, 7])) and np.all(np.isfinite(got[0]))
    with pytest.raises(MvposeError, match="broadcast"):
        sample_bilinear(maps, np.zeros((3, 1, 4, 2)))


def test_bilinear_and_catmull_rom_reproduce_an_affine_map_inside():
    H, W = 12, 14
    vv, uu = np.mgrid[0:H, 0:W]
    image = (0.3 * uu - 0.2 * vv + 5.0).astype(np.float64)
    rng = np.random.default_rng(5)
    uv = np.stack([rng.uniform(2, W - 3, 100), rng.uniform(2, H - 3, 100)], axis=-1)
    want = 0.3 * uv[:, 0] - 0.2 * uv[:, 1] + 5.0
    for mode in ("bilinear", "catmull_rom"):
        np.testing.assert_allclose(sample_bilinear(image, uv, mode=mode), want, atol=1e-9)
    # torch's bicubic (a = -0.75) only approximates a ramp.
    assert np.max(np.abs(sample_bilinear(image, uv, mode="bicubic") - want)) < 0.03
    with pytest.raises(MvposeError, match="mode"):
        sample_bilinear(image, uv, mode="nearest")


@pytest.mark.parametrize("u, v", [(20.3, 11.8), (7.5, 40.49), (33.0, 33.0), (0.2, 63.0)])
def test_argmax_subpixel_methods_on_sampled_gaussians(u, v):
    maps = render_gaussians(np.array([[u, v]]), 64, 64, sigma=2.0).astype(np.float64)
    exact, peak = argmax_subpixel(maps, "gaussian")
    if 1 <= u <= 62 and 1 <= v <= 62:
        np.testing.assert_allclose(exact[0], [u, v], atol=1e-4)  # the log-parabola is exact for a Gaussian
    else:  # on the border the missing neighbour leaves that axis at the integer argmax
        assert np.all(np.abs(exact[0] - [u, v]) <= 0.5 + 1e-9)
    assert peak[0] == pytest.approx(maps.max())
    quad, _ = argmax_subpixel(maps, "quadratic")
    assert np.all(np.abs(quad[0] - [u, v]) < 0.3)
    whole, _ = argmax_subpixel(maps, "none")
    np.testing.assert_array_equal(whole[0], np.unravel_index(np.argmax(maps[0]), (64, 64))[::-1])
    quarter, _ = argmax_subpixel(maps, "quarter")
    assert np.all(np.isin(np.abs(quarter[0] - whole[0]), [0.0, 0.25]))


def test_argmax_subpixel_empty_and_nan_maps_give_nan():
    maps = np.zeros((3, 8, 8))
    maps[1] = np.nan
    maps[2, 3, 4] = 2.0
    maps[2, 0, 0] = np.nan
    uv, peak = argmax_subpixel(maps)
    assert np.all(np.isnan(uv[:2])) and np.all(peak[:2] == 0)
    np.testing.assert_allclose(uv[2], [4.0, 3.0])
    assert peak[2] == 2.0
    with pytest.raises(MvposeError, match="method"):
        argmax_subpixel(maps, "centroid")


def test_crop_affine_maps_the_box_onto_the_crop_grid_and_inverts():
    centre = np.array([[500.0, 400.0], [120.0, 80.0]])
    A = crop_affine(centre, np.array([320.0, 64.0]), (64, 64))
    corners = np.stack([centre - [[160, 160], [32, 32]], centre + [[160, 160], [32, 32]]], axis=1)  # (2, 2, 2)
    np.testing.assert_allclose(apply_affine(A, corners), [[[-0.5, -0.5], [63.5, 63.5]]] * 2, atol=1e-9)
    rng = np.random.default_rng(6)
    pts = rng.uniform(0, 1000, (2, 10, 2))
    np.testing.assert_allclose(apply_affine(invert_affine(A), apply_affine(A, pts)), pts, atol=1e-9)
    B = crop_affine(np.array([10.0, 20.0]), 40.0, (32, 16))
    np.testing.assert_allclose(apply_affine(compose_affine(B, A), pts), apply_affine(B, apply_affine(A, pts)))
    with pytest.raises(MvposeError, match="singular"):
        invert_affine(np.zeros((2, 3)))
    with pytest.raises(MvposeError, match="size"):
        crop_affine(centre, 0.0, (64, 64))


def test_resize_affine_agrees_with_camera_scaled_and_with_affine():
    camera = Camera(K=[[1100.0, 0, 510.0], [0, 1105.0, 495.0], [0, 0, 1]], R=np.eye(3), t=[0.1, -0.2, 4.0],
                    width=1000, height=1000, dist=[-0.2, 0.2, 0.001, -0.001, 0.0], dist_model="plumb_bob")
    rng = np.random.default_rng(7)
    points = rng.uniform(-1, 1, (50, 3))
    A = resize_affine((1000, 1000), (64, 64))
    np.testing.assert_allclose(camera.scaled(64 / 1000).project(points), apply_affine(A, camera.project(points)),
                               atol=1e-9)
    crop = crop_affine(np.array([480.0, 520.0]), 300.0, (256, 256))
    H = heatmap_affine((256, 256), (64, 64), crop)
    np.testing.assert_allclose(camera.with_affine(H, 64, 64).project(points), apply_affine(H, camera.project(points)),
                               atol=1e-9)


def test_cubic_modes_keep_a_sampled_gaussian_peak_where_bilinear_snaps_to_a_pixel():
    line = np.stack([np.linspace(18, 22, 4001), np.full(4001, 10.0)], axis=-1)
    for true_u in (20.1, 20.25, 20.4):
        maps = render_gaussians(np.array([[true_u, 10.0]]), 40, 20, sigma=2.0)[0]
        peak = {mode: line[np.argmax(sample_bilinear(maps, line, mode=mode)), 0]
                for mode in ("bilinear", "bicubic", "catmull_rom")}
        assert abs(peak["catmull_rom"] - true_u) < 0.05
        assert abs(peak["bicubic"] - true_u) < 0.1
        assert peak["bilinear"] == pytest.approx(20.0, abs=1e-3)


def test_rendered_maps_hold_no_denormal_floats_and_flush_tiny_zeroes_them():
    maps = render_gaussians(np.array([[[5.0, 5.0], [60.0, 2.0]]]), 64, 64, sigma=2.0, amplitude=[[1.0, 0.01]])
    tiny = np.finfo(np.float32).tiny
    assert not np.any((maps != 0) & (np.abs(maps) < tiny))
    assert maps[0, 0, 5, 20] > 0 and maps[0, 0, 5, 30] == 0  # exp(-28) kept, exp(-78) flushed
    values = np.array([1.0, 1e-31, -1e-33, 0.5, 1e-40], dtype=np.float32)
    np.testing.assert_array_equal(flush_tiny(values), [1.0, 0.0, 0.0, 0.5, 0.0])
