"""Rendering of the body model and the chamfer terms of its contour (§3.4.2, §3.6.2, §3.6.3).

Modules (import them directly; nothing is imported or compiled here):

* :mod:`mvpose.render.body_mesh` - :class:`BodyMesh`, the per-part tessellation, built once.
* :mod:`mvpose.render.rasterize` - :func:`render_silhouette` (z-buffer mask, part labels,
  depth) for pinhole and orthographic cameras.
* :mod:`mvpose.render.edges` - :func:`silhouette_edges`, :func:`distance_transform`.
* :mod:`mvpose.render.rim_vertices` - :class:`ContourSampler`, :class:`RimVertices`: the
  visible contour vertices of a pose in a view.
* :mod:`mvpose.render.chamfer` - eq. 11 look-ups, D_C (eq. 10) and its gradient (eq. 12).
"""
