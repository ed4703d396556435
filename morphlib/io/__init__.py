"""Files: mesh formats, the mesh database, the artifacts under results/, database checks, and
faults of the machine (atomic writes, full disk, damaged files).
"""
