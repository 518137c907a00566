import numpy as np
import pytest

from mvpose.body.superquadric import inside_outside
from mvpose.cameras.orthographic import OrthographicCamera
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.chamfer import chamfer_lookup
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import render_silhouette
from mvpose.render.rim_vertices import ContourSampler, RimVertices, rim_vertices
from tests.render.conftest import pinhole_at


def _sphere(r):
    return [r, r, r, 1.0, 1.0, 0.0, 0.0]


def _translation(*centres) -> np.ndarray:
    T = np.tile(np.eye(4), (len(centres), 1, 1))
    T[:, :3, 3] = centres
    return T


def test_sphere_rim_is_the_orthographic_circle():
    r, spacing = 0.1, 0.005
    sampler = ContourSampler.from_params([_sphere(r)], spacing)
    c = np.array([0.2, -0.1, 1.0])
    cam = OrthographicCamera.for_azimuth(0.3, 0.4, 500.0, (200, 200))
    rim = sampler.rim(_translation(c), cam)
    assert len(rim) > 100
    # on the sphere, on the limb (normal perpendicular to the view) within one grid step
    np.testing.assert_allclose(np.linalg.norm(rim.world - c, axis=1), r, rtol=1e-9)
    step = 1.5 * spacing / r
    cos_view = np.abs((rim.world - c) @ cam.view_direction) / r
    assert cos_view.max() < np.sin(step)
    # front-facing side of the sign change
    assert ((rim.world - c) @ cam.view_direction <= 0).all()
    # projected: a circle of radius r * scale around the projected centre, no gaps
    uv = cam.project(rim.world) - cam.project(c)
    radius = np.linalg.norm(uv, axis=1)
    assert np.all(radius <= r * cam.scale + 1e-9)
    assert np.all(radius >= r * cam.scale * np.cos(step))
    angles = np.sort(np.arctan2(uv[:, 1], uv[:, 0]))
    gaps = np.diff(np.r_[angles, angles[0] + 2 * np.pi])
    assert gaps.max() < 3 * step
    # no duplicated points (one copy of each pole)
    assert len(np.unique(np.round(rim.world, 12), axis=0)) == len(rim)


def test_sphere_rim_is_the_perspective_outline():
    r, spacing = 0.12, 0.005
    sampler = ContourSampler.from_params([_sphere(r)], spacing)
    c = np.array([0.3, 0.2, 1.3])
    cam = pinhole_at([2.0, -1.5, 1.6], target=[0.0, 0.0, 1.2])
    rim = sampler.rim(_translation(c), cam)
    ray = rim.world - cam.centre
    to_c = c - cam.centre
    angle = np.arccos((ray @ to_c) / (np.linalg.norm(ray, axis=1) * np.linalg.norm(to_c)))
    limb = np.arcsin(r / np.linalg.norm(to_c))
    # the limb cone: angle from the centre direction = asin(r / |c - C|), up to one grid step
    assert np.all(angle <= limb + 1e-12)
    assert np.all(angle > limb - 2e-3)
    assert len(rim) > 100


def test_occluded_rim_vertices_are_removed():
    r = 0.1
    sampler = ContourSampler.from_params([_sphere(r), _sphere(r)], 0.005)
    cam = OrthographicCamera.looking_at([1.0, 0.0, 0.0], scale=400.0, size=(300, 300))
    # sphere 1 behind sphere 0, shifted sideways by 1.2 r: their outlines overlap
    T = _translation([0.0, 0.0, 0.0], [0.5, 1.2 * r, 0.0])
    full = sampler.rim(T, cam, silhouette_only=True)
    partial = sampler.rim(T, cam, silhouette_only=False)

    def inside_disc(rim, q):
        uv_q = cam.project(T[q, :3, 3])
        return np.linalg.norm(cam.project(rim.world) - uv_q, axis=1) < r * cam.scale - 1e-6

    # silhouette_only: no kept vertex projects inside the other sphere's disc (in front or
    # behind it), i.e. all lie on the outline of the union
    for p in (0, 1):
        assert not inside_disc(full, 1 - p)[full.part == p].any()
    # without it, only occlusion by the volume counts: hidden parts of sphere 1 stay
    assert inside_disc(partial, 0)[partial.part == 1].sum() > 10
    assert len(full) < len(partial)
    # sphere 0 (in front) keeps its whole outline without silhouette_only
    alone = ContourSampler.from_params([_sphere(r)], 0.005).rim(T[:1], cam)
    assert (partial.part == 0).sum() == len(alone)
    # intersecting spheres: no kept vertex lies inside the other one
    T2 = _translation([0.0, 0.0, 0.0], [0.05, 0.12, 0.03])
    for silhouette_only in (False, True):
        rim = sampler.rim(T2, cam, silhouette_only=silhouette_only)
        for p in (0, 1):
            other = rim.world[rim.part == p] - T2[1 - p, :3, 3]
            assert (inside_outside(_sphere(r), other) >= 1.0 - 1e-9).all()


@pytest.mark.parametrize("camera_name", ["pinhole", "pinhole_distorted", "ortho"])
@pytest.mark.parametrize("pose", [0, 1, 2])
def test_body_rim_lies_on_the_rendered_silhouette_edge(request, model, fk, camera_name, pose):
    cam = request.getfixturevalue(camera_name)
    sampler = request.getfixturevalue("sampler")
    T = fk.part_transforms[pose]
    fine = _fine_mesh(model)
    rendering = render_silhouette(fine, T, cam)
    edges = silhouette_edges(rendering.mask)
    dt = distance_transform(edges)
    rim = rim_vertices(sampler, T, cam)
    assert isinstance(rim, RimVertices) and len(rim) > 100
    uv = cam.project(rim.world)
    w, h = cam.size
    seen = (uv[:, 0] > 2) & (uv[:, 0] < w - 3) & (uv[:, 1] > 2) & (uv[:, 1] < h - 3)
    assert seen.mean() > 0.8  # (a hand may leave the small exemplar image)
    d = chamfer_lookup(dt, uv[seen])
    assert d.mean() < 1.0
    assert np.percentile(d, 95) < 2.0
    # and the rim covers the silhouette: almost every edge pixel is near a rim vertex
    rim_img = np.zeros_like(edges)
    ij = np.clip(np.rint(uv[:, ::-1]).astype(int), 0, np.array(edges.shape) - 1)
    rim_img[ij[:, 0], ij[:, 1]] = 255
    near = distance_transform(rim_img)[edges > 0]
    assert (near < 2.5).mean() > 0.9
    # vertices stay on their parts (local F = 1) and world = T @ local
    np.testing.assert_allclose(rim.moved(T).world, rim.world, atol=1e-12)


_FINE = {}


def _fine_mesh(model):
    if "mesh" not in _FINE:
        _FINE["mesh"] = BodyMesh.from_model(model, 32, 48)
    return _FINE["mesh"]


def test_rim_input_errors(sampler, fk):
    with pytest.raises(ValueError, match="part_transforms"):
        sampler.rim(fk.part_transforms, object())
    with pytest.raises(TypeError, match="camera"):
        sampler.rim(fk.part_transforms[0], object())
    with pytest.raises(ValueError, match="spacing"):
        ContourSampler.from_params([_sphere(0.1)], 0.0)


def _random_params(rng, n):
    """Superquadric parameters (a1, a2, a3, e1, e2, tx, ty) of convex, pinched and tapered parts."""
    return np.column_stack(
        [
            rng.uniform(0.03, 0.3, (n, 3)),
            rng.uniform(0.2, 1.8, (n, 2)),
            rng.uniform(-0.6, 0.6, (n, 2)),
        ]
    )


def _points_inside(rng, params, n=20000):
    """Per part p: (p, the points of n uniform samples of its local box (a (1 + |t|), a3) with F < 1 (eq. 1))."""
    for p, (a1, a2, a3, _e1, _e2, tx, ty) in enumerate(params):
        half = np.array([a1 * (1 + abs(tx)), a2 * (1 + abs(ty)), a3])
        pts = rng.uniform(-1, 1, (n, 3)) * half
        yield p, pts[inside_outside(params[p], pts) < 1.0]


def test_superset_ellipsoid_contains_every_inside_point(model):
    """Every point with F < 1 (eq. 1, computed directly) lies inside its part's superset ellipsoid."""
    from mvpose.render import _rim_kernels as rk

    rng = np.random.default_rng(0)
    params = np.concatenate([model.sq_params, _random_params(rng, 40)])
    ell = np.empty((len(params), 3))
    rk.superset_ellipsoids(params, ell)
    assert (ell > 0).all()
    n_inside = 0
    for p, pts in _points_inside(rng, params):
        n_inside += len(pts)
        q = (pts**2 * ell[p]).sum(axis=1)
        assert (q < 1.0).all(), f"part {p}: a point with F < 1 lies outside the ellipsoid (max {q.max()})"
    assert n_inside > 100_000
    # A taper factor that reaches zero gets no ellipsoid.
    rk.superset_ellipsoids(np.array([[0.1, 0.1, 0.2, 1.0, 1.0, 1.0, 0.0]]), ell[:1])
    np.testing.assert_array_equal(ell[0], 0.0)


def test_superset_cones_contain_every_inside_point(model):
    """Every point with F < 1 (eq. 1, computed directly) lies inside its part's superset cone on its side of z = 0."""
    from mvpose.render import _rim_kernels as rk

    rng = np.random.default_rng(4)
    params = np.concatenate([model.sq_params, _random_params(rng, 40)])
    params[-10:, 6] = -params[-10:, 6]  # tapers of opposite signs in x and y
    cone = np.empty((len(params), 5))
    rk.superset_cones(params, cone)
    assert (cone[:, 2] >= 1.0).all()
    n_inside = 0
    for p, pts in _points_inside(rng, params):
        n_inside += len(pts)
        x, y, z = pts.T
        tau = np.where(z >= 0.0, cone[p, 3], cone[p, 4])
        q = x**2 * cone[p, 0] + y**2 * cone[p, 1] - cone[p, 2] * (1.0 + tau * z) ** 2
        assert (q < 0.0).all(), f"part {p}: a point with F < 1 lies outside the cones (max {q.max()})"
    assert n_inside > 100_000
    # A taper factor that reaches zero gets no cone.
    rk.superset_cones(np.array([[0.1, 0.1, 0.2, 1.0, 1.0, 0.0, -1.0]]), cone[:1])
    np.testing.assert_array_equal(cone[0], 0.0)


def test_cone_quadratic_minimum_is_the_least_value_on_the_interval():
    """_cone_quadratic_min against dense sampling of the quadratic (both signs of its leading coefficient)."""
    from mvpose.render import _rim_kernels as rk

    rng = np.random.default_rng(5)
    for _ in range(300):
        ix, iy = rng.uniform(10, 400, 2)
        c, tau = rng.uniform(1.0, 1.5), rng.uniform(-3.0, 3.0)
        o, d = rng.uniform(-0.3, 0.3, 3), rng.normal(size=3)
        lo, hi = np.sort(rng.uniform(-0.5, 0.5, 2))
        s = np.linspace(lo, hi, 20001)
        pts = o + s[:, None] * d
        want = (pts[:, 0] ** 2 * ix + pts[:, 1] ** 2 * iy - c * (1.0 + tau * pts[:, 2]) ** 2).min()
        got = rk._cone_quadratic_min(ix, iy, c, tau, *o, *d, lo, hi)
        assert got <= want + 1e-9
        assert got >= want - 1e-3 * max(1.0, abs(want))


def test_line_search_answers_are_unchanged_by_the_superset_tests(model):
    """line_enters_part with the superset ellipsoid and cones answers as the plain search (rows of zeros)."""
    from mvpose.render import _rim_kernels as rk
    from mvpose.render.rim_vertices import LINE_REFINE, LINE_SAMPLES

    rng = np.random.default_rng(1)
    params = np.concatenate([model.sq_params, _random_params(rng, 20)])
    params[-5:, 6] = -params[-5:, 6]
    sampler = ContourSampler.from_params(params)
    ell = np.empty((len(params), 3))
    rk.superset_ellipsoids(params, ell)
    cone = np.empty((len(params), 5))
    rk.superset_cones(params, cone)
    ell_off = np.zeros_like(ell)
    cone_off = np.zeros_like(cone)
    hits = misses = by_ellipsoid = by_cone = 0
    for q in range(len(params)):
        lo, hi = sampler.box_lo[q], sampler.box_hi[q]
        for k in range(600):
            o = rng.uniform(-1.5, 1.5, 3) * hi
            d = rng.normal(size=3)
            if k % 10 == 0:
                d[2] = 0.0  # lines parallel to z = 0
            d /= np.linalg.norm(d)
            want = rk.line_enters_part(params, q, o, d, lo, hi, LINE_SAMPLES, LINE_REFINE, ell_off, cone_off)
            for e, cn in ((ell, cone_off), (ell_off, cone), (ell, cone)):
                assert rk.line_enters_part(params, q, o, d, lo, hi, LINE_SAMPLES, LINE_REFINE, e, cn) == want
            s0, s1 = rk._slab(o, d, lo, hi)
            if not want and s0 <= s1:
                misses += 1
                by_ellipsoid += rk._misses_ellipsoid(ell, q, o, d, s0, s1)
                by_cone += rk.misses_cones(cone, 0, q, *o, *d, s0, s1)
            hits += want
    assert hits > 1000 and misses > 1000
    assert by_ellipsoid > 0.3 * misses and by_cone > 0.3 * misses


def _brute_force_rim(sampler, T, camera, silhouette_only):
    """Visible rim vertices with every (vertex, other part) pair tested: no bounding spheres, no test order.

    A part's rim candidates are those it has with every other part moved 1 km away (nothing to hide them);
    a candidate is hidden when it lies inside another part (F < 1) or, with ``silhouette_only``, when its
    camera line enters one (the kernel's line search).
    """
    from mvpose.body._superquadric_kernels import inside_outside_fast
    from mvpose.render import _rim_kernels as rk
    from mvpose.render.rim_vertices import LINE_REFINE, LINE_SAMPLES

    params = sampler.params
    ell = np.empty((sampler.n_parts, 3))
    rk.superset_ellipsoids(params, ell)
    cone = np.empty((sampler.n_parts, 5))
    rk.superset_cones(params, cone)
    world, part = [], []
    for p in range(sampler.n_parts):
        apart = T.copy()
        for q in range(sampler.n_parts):
            if q != p:
                apart[q, :3, 3] += [1000.0 * (q + 1), 0.0, 0.0]
        alone = sampler.rim(apart, camera, silhouette_only=False)
        for x in alone.world[alone.part == p]:
            ray = x - camera.centre if hasattr(camera, "K") else camera.view_direction
            ray = ray / np.linalg.norm(ray)
            hidden = False
            for q in range(sampler.n_parts):
                if q == p:
                    continue
                R, t = T[q, :3, :3], T[q, :3, 3]
                o, d = R.T @ (x - t), R.T @ ray
                if inside_outside_fast(*params[q], *o) < 1.0 or (
                    silhouette_only
                    and rk.line_enters_part(
                        params, q, o, d, sampler.box_lo[q], sampler.box_hi[q], LINE_SAMPLES, LINE_REFINE, ell, cone
                    )
                ):
                    hidden = True
                    break
            if not hidden:
                world.append(x)
                part.append(p)
    return np.array(world).reshape(-1, 3), np.array(part, dtype=np.int32)


@pytest.mark.parametrize("silhouette_only", [True, False])
def test_rim_occlusion_equals_testing_every_part_pair(request, model, sampler, silhouette_only):
    """The kernel's occlusion pass (bounding-sphere masks, last occluder first) keeps what brute force keeps."""
    from mvpose.body.kinematics import forward_kinematics

    rng = np.random.default_rng(3)
    poses = np.radians(rng.uniform(-60, 60, (6, 13)))
    poses[:, 2] = rng.uniform(-np.pi, np.pi, 6)
    fk = forward_kinematics(model, poses, np.tile([0.1, -0.2, 1.1], (6, 1)))
    n_hidden = 0
    for camera_name in ("pinhole", "pinhole_distorted", "ortho"):
        camera = request.getfixturevalue(camera_name)
        for T in fk.part_transforms:
            got = sampler.rim(T, camera, silhouette_only=silhouette_only)
            world, part = _brute_force_rim(sampler, T, camera, silhouette_only)
            # The same vertices, in the kernel's order (by part, then grid index) in both.
            np.testing.assert_array_equal(got.part, part)
            np.testing.assert_allclose(got.world, world, rtol=0, atol=1e-12)
            n_hidden += len(sampler.rim(T, camera, silhouette_only=False)) - len(got) if silhouette_only else 0
    assert not silhouette_only or n_hidden > 500  # the poses hide many rim vertices by the line test
