"""Inputs outside the database (Sec. 3.5): landmarks, correspondence remeshing to the database
connectivity, deformation transfer of the references, and the foreign morph.
"""
