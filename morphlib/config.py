"""The workflow configuration: values given on the command line arrive as text."""

import re

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def coerce_numbers(config):
    """Turn numeric strings inside nested entries into numbers, in place, and return ``config``.

    ``snakemake --config 'interpolation={"eps": 2}'`` hands over ``{"eps": "2"}``; the schema
    would then refuse it. Top-level values are Snakemake's own business and left alone; so are
    strings that are not numbers (names, axes such as ``"y"``).
    """

    def walk(value):
        if isinstance(value, dict):
            return {k: walk(v) for k, v in value.items()}
        if isinstance(value, list):
            return [walk(v) for v in value]
        if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
            text = value.strip()
            return int(text) if re.fullmatch(r"[+-]?\d+", text) else float(text)
        return value

    for key, value in list(config.items()):
        if isinstance(value, (dict, list)):
            config[key] = walk(value)
    return config
