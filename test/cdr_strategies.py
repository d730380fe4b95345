"""Hypothesis strategies shared by the tests that feed damaged serialised messages."""

from hypothesis import strategies as st


@st.composite
def damaged_bytes(draw, valid: bytes) -> bytes:
    """Draw random bytes, or the serialised message ``valid`` cut short or partly overwritten."""
    kind = draw(st.sampled_from(['random', 'cut', 'overwrite']))
    if kind == 'random':
        return draw(st.binary(max_size=2 * len(valid)))
    if kind == 'cut':
        return valid[:draw(st.integers(0, len(valid) - 1))]
    start = draw(st.integers(0, len(valid) - 1))
    patch = draw(st.binary(min_size=1, max_size=16))
    return valid[:start] + patch + valid[start + len(patch):]
