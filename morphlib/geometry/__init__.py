"""Mesh primitives on plain arrays: edges, cotangent Laplacian, normals, areas and volume;
rigid and similarity alignment; deformation gradients; local-step operators; remeshing.
"""
