"""The online stage (Sec. 3.3-3.4): shortest path through the shape spaces, the path variants,
reference-guided ARAP interpolation and keyframe placement of the frames.
"""
