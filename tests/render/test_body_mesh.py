import numpy as np
import pytest

from mvpose.body.superquadric import inside_outside
from mvpose.render.body_mesh import BodyMesh


def test_mesh_concatenates_closed_part_meshes(model, mesh):
    n_u, n_v = 16, 24
    P = model.n_parts
    assert mesh.n_parts == P
    assert mesh.n_vertices == P * (n_v * (n_u - 1) + 2)
    assert mesh.n_triangles == P * 2 * n_v * (n_u - 1)
    assert mesh.vertices.dtype == np.float64 and mesh.triangles.dtype == np.int32
    assert not mesh.vertices.flags.writeable
    for p in range(P):
        tri = mesh.triangles[mesh.triangle_part == p]
        # every triangle uses vertices of its own part only
        assert (mesh.vertex_part[tri] == p).all()
        # closed: every undirected edge is shared by exactly two triangles, once each way
        edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        directed = {tuple(e) for e in edges.tolist()}
        assert len(directed) == len(edges)
        assert all((b, a) in directed for a, b in directed)
        # vertices on the part's surface (F = 1)
        F = inside_outside(model.sq_params[p], mesh.vertices[mesh.vertex_part == p])
        np.testing.assert_allclose(F, 1.0, atol=1e-9)
        # outward winding: (b - a) x (c - a) points away from the local origin on average
        v = mesh.vertices
        n = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
        assert (np.einsum("ij,ij->i", n, v[tri].mean(axis=1)) > 0).mean() > 0.99


def test_mesh_input_errors(model):
    with pytest.raises(ValueError, match="sq_params"):
        BodyMesh.from_params(np.ones((3, 6)))
    with pytest.raises(ValueError, match="n_u"):
        BodyMesh.from_model(model, 1, 8)
    with pytest.raises(ValueError, match="triangle indices"):
        BodyMesh(np.zeros((3, 3)), np.zeros(3), [[0, 1, 3]], [0], 1)
    with pytest.raises(ValueError, match="vertex_part"):
        BodyMesh(np.zeros((3, 3)), [0, 0, 2], [[0, 1, 2]], [0], 1)
