"""The offline stage (Sec. 3.1-3.2): Eq. 1 distances, database upsampling, local shape spaces
by Affinity Propagation, the scalable variant for large databases, and prepared spaces.
"""
