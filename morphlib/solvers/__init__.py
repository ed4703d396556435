"""Numerical machinery: sparse factorisation, ARAP rotations and system (Eq. 5, 8), compiled
kernels, the simplex QP and graph shortest paths of the path step (Sec. 3.3), the Eq. 8 fit.
"""
