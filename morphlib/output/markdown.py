"""Tables of the report as GitHub markdown."""

import numpy as np


def to_markdown(frame, float_format="{:.4g}"):
    """A pandas DataFrame as a GitHub markdown table (no extra dependency)."""
    cells = [[("" if (isinstance(v, float) and np.isnan(v)) else float_format.format(v)) if isinstance(v, float)
              else str(v) for v in row] for row in frame.itertuples(index=False)]
    header = "| " + " | ".join(map(str, frame.columns)) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    return "\n".join([header, rule] + ["| " + " | ".join(row) + " |" for row in cells]) + "\n"
