"""Judging morphs: quality metrics, the realism protocols, the experiments and the baseline
interpolators (linear, Poisson, ARAP, space-time, morphomatics) they are compared with.
"""
