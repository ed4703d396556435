"""What a user looks at: headless rendering, paper figures, the interactive viewer page,
the landmark picking page and animated glTF export.
"""
