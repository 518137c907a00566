import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mvpose.cameras.orthographic import OrthographicCamera
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.edges import silhouette_edges
from mvpose.render.rasterize import Rendering, render_silhouette
from tests.render.conftest import ROOT as ROOT_T
from tests.render.conftest import pinhole_at
from tests.render.naive_render import painter_mask, ray_cast


def _pose_transform(rng, centre) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    T[:3, 3] = centre
    return T[None]


def _iou(a, b) -> float:
    a, b = a > 0, b > 0
    return (a & b).sum() / (a | b).sum()


def test_orthographic_ellipsoid_matches_analytic_ellipse():
    rng = np.random.default_rng(1)
    axes = np.array([0.12, 0.07, 0.2])
    mesh = BodyMesh.from_params([[*axes, 1.0, 1.0, 0.0, 0.0]], 48, 64)
    T = _pose_transform(rng, [0.3, -0.2, 1.1])
    cam = OrthographicCamera.for_azimuth(0.4, 0.2, 1.0, (160, 140))
    scale = 300.0
    cc = cam.R @ T[0, :3, 3]
    cam = OrthographicCamera(cam.R, scale, (77.3 - scale * cc[0], 71.6 - scale * cc[1]), (160, 140))
    r = render_silhouette(mesh, T, cam)
    # analytic projected ellipse: B = top-left 2x2 of (R Q) diag(a^2) (R Q)^T
    RQ = cam.R @ T[0, :3, :3]
    B = (RQ @ np.diag(axes**2) @ RQ.T)[:2, :2]
    centre = scale * (cam.R @ T[0, :3, 3])[:2] + np.array(cam.centre)
    yy, xx = np.mgrid[0:140, 0:160]
    q = (np.stack([xx, yy], -1) - centre) / scale
    inside = np.einsum("...i,ij,...j->...", q, np.linalg.inv(B), q) <= 1.0
    assert inside.sum() > 2000
    assert _iou(r.mask, inside) > 0.98
    assert r.mask.dtype == np.uint8 and set(np.unique(r.mask)) <= {0, 255}
    assert np.array_equal(r.labels >= 0, r.mask > 0)


def test_perspective_sphere_matches_analytic_disc():
    radius = 0.15
    mesh = BodyMesh.from_params([[radius, radius, radius, 1.0, 1.0, 0.0, 0.0]], 48, 64)
    T = np.eye(4)
    T[:3, 3] = [0.2, 0.1, 1.3]
    cam = pinhole_at([3.0, -2.5, 1.8], target=[0.0, 0.0, 1.2])
    r = render_silhouette(mesh, T[None], cam)
    c = cam.R @ T[:3, 3] + cam.t  # sphere centre, camera frame
    w, h = cam.size
    yy, xx = np.mgrid[0:h, 0:w]
    d = np.stack([xx, yy, np.ones_like(xx)], -1) @ np.linalg.inv(cam.K).T
    cos = (d @ c) / (np.linalg.norm(d, axis=-1) * np.linalg.norm(c))
    inside = cos >= np.cos(np.arcsin(radius / np.linalg.norm(c)))
    assert inside.sum() > 1000
    assert _iou(r.mask, inside) > 0.98


@pytest.mark.parametrize("camera_name", ["pinhole", "pinhole_distorted", "ortho"])
@pytest.mark.parametrize("pose", [0, 1, 2])
def test_mask_matches_painter_reference(request, mesh, fk, camera_name, pose):
    cam = request.getfixturevalue(camera_name)
    T = fk.part_transforms[pose]
    r = render_silhouette(mesh, T, cam)
    ref_mask, _ = painter_mask(mesh, T, cam)
    n_body = (ref_mask > 0).sum()
    assert n_body > 1500
    x0, y0, x1, y1 = r.bbox
    assert not r.mask[:, :x0].any() and not r.mask[:, x1:].any()
    assert not r.mask[:y0].any() and not r.mask[y1:].any()
    disagree = (r.mask > 0) != (ref_mask > 0)
    # cv2 fills every pixel its outline touches, so edge pixels may differ; elsewhere
    # (> 99.5 % of the pixels required) the masks agree
    ring = cv2.dilate(silhouette_edges(ref_mask), np.ones((3, 3), np.uint8)) > 0
    assert disagree[~ring].mean() < 0.005
    assert disagree[y0:y1, x0:x1].mean() < 0.05
    assert _iou(r.mask, ref_mask) > 0.9


@pytest.mark.parametrize("camera_name", ["pinhole", "ortho"])
def test_depth_and_labels_match_ray_cast(request, mesh, fk, camera_name):
    cam = request.getfixturevalue(camera_name)
    T = fk.part_transforms[2]
    r = render_silhouette(mesh, T, cam)
    rng = np.random.default_rng(3)
    rows, cols = np.nonzero(r.mask)
    pick = rng.choice(len(rows), size=150, replace=False)
    pixels = np.c_[cols[pick], rows[pick]].astype(np.float64)
    ref_depth, ref_part = ray_cast(mesh, T, cam, pixels)
    got_depth = r.depth[rows[pick], cols[pick]].astype(np.float64)
    got_part = r.labels[rows[pick], cols[pick]]
    hit = np.isfinite(ref_depth)
    assert hit.mean() > 0.97  # misses only at the rim (vertex snapping to 1/256 px)
    # vertices are snapped to 1/256 px: on steep surfaces that moves the depth by < 0.2 mm
    np.testing.assert_allclose(got_depth[hit], ref_depth[hit], rtol=1e-5, atol=2e-4)
    assert np.median(np.abs(got_depth[hit] - ref_depth[hit])) < 2e-5
    # labels: the nearest part, except where two parts' surfaces are within 1 mm
    agree = got_part[hit] == ref_part[hit]
    assert agree.mean() > 0.97
    # background
    assert np.isinf(r.depth[r.mask == 0]).all() and (r.labels[r.mask == 0] == -1).all()


def test_out_buffers_reused_and_only_bbox_cleared(mesh, fk, pinhole):
    first = render_silhouette(mesh, fk.part_transforms[1], pinhole)
    again = render_silhouette(mesh, fk.part_transforms[2], pinhole, out=first)
    fresh = render_silhouette(mesh, fk.part_transforms[2], pinhole)
    assert again.mask is first.mask and again.depth is first.depth
    np.testing.assert_array_equal(again.mask, fresh.mask)
    np.testing.assert_array_equal(again.labels, fresh.labels)
    np.testing.assert_array_equal(again.depth, fresh.depth)
    assert again.bbox == fresh.bbox
    # a pose out of view clears the previous body completely
    T = fk.part_transforms[2].copy()
    T[:, :3, 3] += [0.0, 0.0, 50.0]
    gone = render_silhouette(mesh, T, pinhole, out=again)
    assert not gone.mask.any() and gone.bbox == (0, 0, 0, 0) and gone.n_triangles == 0
    assert (gone.labels == -1).all() and np.isinf(gone.depth).all()


@pytest.mark.parametrize("camera_name", ["pinhole", "pinhole_distorted"])
def test_mask_only_render_equals_the_z_buffer_mask(request, mesh, fk, camera_name):
    """Without the z-buffer the silhouette is the same, also when its buffers are reused across poses."""
    cam = request.getfixturevalue(camera_name)
    out = None
    for T in [*fk.part_transforms, fk.part_transforms[0]]:
        full = render_silhouette(mesh, T, cam)
        out = render_silhouette(mesh, T, cam, out=out, mask_only=True)
        np.testing.assert_array_equal(out.mask, full.mask)
        assert out.bbox == full.bbox and out.n_triangles == full.n_triangles
        assert out.labels is None and out.depth is None
    with pytest.raises(ValueError, match="same kind"):
        render_silhouette(mesh, fk.part_transforms[0], cam, out=out)
    with pytest.raises(ValueError, match="same kind"):
        render_silhouette(mesh, fk.part_transforms[0], cam, out=full, mask_only=True)


def _flat_mesh(vertices, triangles) -> BodyMesh:
    vertices = np.asarray(vertices, float)
    triangles = np.asarray(triangles)
    return BodyMesh(vertices, np.zeros(len(vertices)), triangles, np.zeros(len(triangles)), 1)


def test_top_left_fill_rule_and_no_gaps():
    # square with corners on pixel centres (0,0)-(4,4), split along its diagonal; with
    # an identity orthographic camera image = world x, y.  Front-facing = negative area.
    cam = OrthographicCamera(np.eye(3), 1.0, (0.0, 0.0), (8, 8))
    quad = _flat_mesh([[0, 0, 1], [0, 4, 1], [4, 4, 1], [4, 0, 1]], [[0, 1, 2], [0, 2, 3]])
    r = render_silhouette(quad, np.eye(4)[None], cam)
    expected = np.zeros((8, 8), bool)
    expected[0:4, 0:4] = True  # top and left edges drawn, right and bottom not
    np.testing.assert_array_equal(r.mask > 0, expected)
    # reversed winding is back-facing: culled
    back = _flat_mesh([[0, 0, 1], [4, 4, 1], [0, 4, 1]], [[0, 1, 2]])
    assert not render_silhouette(back, np.eye(4)[None], cam).mask.any()


def test_triangles_behind_near_plane_are_rejected(mesh, fk):
    # camera inside the torso looking out: triangles crossing z <= near are dropped, no crash
    cam = pinhole_at(fk.part_transforms[0, 0, :3, 3] + [0.0, 0.0, 0.01], target=[5.0, 0.0, 1.2])
    r = render_silhouette(mesh, fk.part_transforms[0], cam, near=0.05)
    assert r.mask.shape == (480, 640)
    zs = r.depth[r.mask > 0]
    assert (zs > 0.05).all()


def test_input_errors(mesh, fk, pinhole, ortho):
    with pytest.raises(ValueError, match="part_transforms"):
        render_silhouette(mesh, fk.part_transforms, pinhole)
    r = render_silhouette(mesh, fk.part_transforms[0], ortho)
    with pytest.raises(ValueError, match="image size"):
        render_silhouette(mesh, fk.part_transforms[0], pinhole, out=r)
    with pytest.raises(TypeError, match="camera"):
        render_silhouette(mesh, fk.part_transforms[0], object())
    with pytest.raises(ValueError, match="near"):
        render_silhouette(mesh, fk.part_transforms[0], pinhole, near=0.0)
    assert isinstance(r, Rendering) and r.size == (128, 128)
    assert r.mask[r.crop()].any()


def _mask_both_ways(mesh, T, cam):
    """(triangle-by-triangle mask, polygon-per-part mask, boxes, parts filled as polygons) of one pinhole render."""
    from mvpose.render import _raster_kernels as rk
    from mvpose.render.rasterize import DEFAULT_NEAR

    w, h = cam.size
    K = cam.K
    args = (np.ascontiguousarray(cam.R), np.ascontiguousarray(cam.t), K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    dist = np.ascontiguousarray(cam.dist, dtype=np.float64)
    tri, poly = np.full((h, w), 7, np.uint8), np.full((h, w), 7, np.uint8)  # stale content: cleared by the renders
    b_tri, b_poly = np.zeros(4, np.int64), np.zeros(4, np.int64)
    full = np.array([0, 0, w, h], np.int64)
    rk.render_perspective(
        mesh.vertices, mesh.vertex_part, mesh.triangles, mesh.triangle_part, T, *args, dist, DEFAULT_NEAR,
        full.copy(), tri, np.empty((1, 1), np.int8), np.empty((1, 1), np.float32), b_tri, True,
    )  # fmt: skip
    n_poly = rk.render_perspective_mask(
        mesh.vertices, mesh.vertex_part, mesh.triangles, mesh.edge_table, T, *args, dist, DEFAULT_NEAR,
        full.copy(), poly, b_poly,
    )  # fmt: skip
    return tri, poly, b_tri, b_poly, n_poly


@pytest.mark.parametrize("resolution", [(8, 12), (16, 24)])
def test_one_polygon_per_part_fills_the_same_pixels_as_the_triangles(model, resolution):
    """The mask-only fill of rendering verification: each convex part's outline as one polygon, bit for bit
    the triangles' pixels, over random poses, distances, image scales and lens distortion."""
    from mvpose.body.kinematics import forward_kinematics

    mesh = BodyMesh.from_model(model, *resolution)
    rng = np.random.default_rng(4)
    n_poly = n_parts = 0
    for trial in range(120):
        a = rng.uniform(0.0, 2.0 * np.pi)
        centre = ROOT_T + rng.uniform(1.0, 6.0) * np.array([np.cos(a), np.sin(a), rng.uniform(-0.3, 0.6)])
        dist = np.array([-0.25, 0.08, 1e-3, -5e-4, -0.01]) if trial % 3 == 0 else None
        cam = pinhole_at(centre, ROOT_T + rng.normal(0.0, 0.2, 3), dist=dist).scaled(rng.choice([0.15, 0.3, 1.0]))
        pose = np.radians(rng.uniform(-60.0, 120.0, 13))
        pose[2] = rng.uniform(-np.pi, np.pi)
        T = forward_kinematics(model, pose, ROOT_T + rng.normal(0.0, 0.3, 3)).part_transforms[0]
        tri, poly, b_tri, b_poly, n = _mask_both_ways(mesh, T, cam)
        np.testing.assert_array_equal(poly, tri)
        np.testing.assert_array_equal(b_poly, b_tri)
        n_poly, n_parts = n_poly + n, n_parts + mesh.n_parts
    assert n_poly > 0.6 * n_parts  # the polygons, not the fallback, drew most parts (8 x 12: 90 %, 16 x 24: 67 %)


def test_polygon_fill_falls_back_where_a_part_is_not_convex_or_behind_the_camera(model, fk):
    from mvpose.render import _raster_kernels as rk

    mesh = BodyMesh.from_model(model, 8, 12)
    # An hourglass torso: one ring pulled in to a third, a non-convex outline from the side.
    v = mesh.vertices.copy()
    torso = np.flatnonzero(mesh.vertex_part == 0)
    ring = torso[1 + 3 * 12 : 1 + 4 * 12]
    v[ring, :2] *= 0.3
    waisted = BodyMesh(v, mesh.vertex_part, mesh.triangles, mesh.triangle_part, mesh.n_parts)
    T = fk.part_transforms[0]
    cam = pinhole_at(T[0, :3, 3] + [4.0, 0.3, 0.2], target=T[0, :3, 3])
    tri, poly, b_tri, b_poly, n = _mask_both_ways(waisted, T, cam)
    np.testing.assert_array_equal(poly, tri)
    np.testing.assert_array_equal(b_poly, b_tri)
    assert n < waisted.n_parts and tri.any()
    # A camera inside the torso: vertices behind the near plane, those parts drawn triangle by triangle.
    inside = pinhole_at(T[0, :3, 3] + [0.0, 0.0, 0.01], target=[5.0, 0.0, 1.2])
    tri, poly, b_tri, b_poly, n = _mask_both_ways(mesh, T, inside)
    np.testing.assert_array_equal(poly, tri)
    np.testing.assert_array_equal(b_poly, b_tri)
    assert n < mesh.n_parts
    # The convex polygon fill alone: a square with corners on pixel centres, by the top-left rule.
    q = np.array([0, 0, 4, 4]) * rk.SUBPIXEL  # (x, y) corners (0,0) (4,0) (4,4) (0,4), positively oriented
    x0, y0 = q[[0, 2, 2, 0]], q[[0, 0, 2, 2]]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    m = np.zeros((8, 8), np.uint8)
    assert rk.fill_convex_mask(x0, y0, x1, y1, 4, np.array([0, 0, 8, 8]), m) == 4
    expected = np.zeros((8, 8), bool)
    expected[0:4, 0:4] = True
    np.testing.assert_array_equal(m > 0, expected)


def test_convex_fill_equals_testing_every_pixel_centre():
    """fill_convex_mask (edge by edge, row spans) against each pixel centre tested against every edge function."""
    from scipy.spatial import ConvexHull

    from mvpose.render import _raster_kernels as rk

    rng = np.random.default_rng(7)
    S = rk.SUBPIXEL
    n_pixels = 0
    for trial in range(200):
        pts = rng.uniform(-3.0, 21.0, (int(rng.integers(3, 12)), 2))
        if trial % 4 == 0:
            pts = np.unique(np.round(pts), axis=0)  # vertices on pixel centres: the ties of the fill rule
            if len(pts) < 3 or np.linalg.matrix_rank(pts[1:] - pts[0]) < 2:
                continue
        hull = pts[ConvexHull(pts).vertices]  # counter-clockwise: E >= 0 inside
        q = np.rint(hull * S).astype(np.int64)
        x0, y0 = q[:, 0], q[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        bbox = np.array([0, 0, 18, 16]) if trial % 2 else np.array([2, 1, 12, 14])
        got = np.zeros((16, 18), np.uint8)
        rk.fill_convex_mask(x0, y0, x1, y1, len(q), bbox, got)
        py, px = np.mgrid[0:16, 0:18] * S
        inside = np.ones((16, 18), bool)
        for e in range(len(q)):
            dx, dy = x1[e] - x0[e], y1[e] - y0[e]
            E = dx * (py - y0[e]) - dy * (px - x0[e])
            owns = dy < 0 or (dy == 0 and dx > 0)
            inside &= (E > 0) | ((E == 0) & owns)
        clip = np.zeros_like(inside)
        clip[bbox[1] : bbox[3], bbox[0] : bbox[2]] = True
        np.testing.assert_array_equal(got > 0, inside & clip, err_msg=f"trial {trial}")
        n_pixels += (inside & clip).sum()
    assert n_pixels > 5000


def test_edge_table_of_closed_and_broken_meshes(model):
    mesh = BodyMesh.from_model(model, 8, 12)
    vo, to, eo, v0, v1, ta, tb = mesh.edge_table
    assert vo[-1] == mesh.n_vertices and to[-1] == mesh.n_triangles and eo[-1] == 3 * mesh.n_triangles // 2
    tris = mesh.triangles
    for k in range(0, eo[-1], 97):  # edge k runs v0 -> v1 in ta's winding and back in tb's
        for t, (a, b) in ((ta[k], (v0[k], v1[k])), (tb[k], (v1[k], v0[k]))):
            cyc = [*tris[t], tris[t][0]]
            assert any(cyc[i] == a and cyc[i + 1] == b for i in range(3))
    open_mesh = BodyMesh(mesh.vertices, mesh.vertex_part, tris[1:], mesh.triangle_part[1:], mesh.n_parts)
    assert open_mesh.edge_table is None  # a hole: edges with one triangle
    flipped = tris.copy()
    flipped[0] = flipped[0, ::-1]
    assert BodyMesh(mesh.vertices, mesh.vertex_part, flipped, mesh.triangle_part, mesh.n_parts).edge_table is None
