"""The automaton's mode colours, shared by plots, video and the MCAP scene (paper Fig. 9's LEDs)."""

from matplotlib import colormaps

#: Paper Fig. 9: the LED colours of the first three modes (green, blue, red).
_PAPER_COLORS = ((0.10, 0.70, 0.25), (0.15, 0.35, 0.90), (0.90, 0.15, 0.15))


def mode_color(mode: int) -> tuple:
    """RGB in [0, 1] of a mode (the paper's LED colours for the first three, tab10 after)."""
    if mode < len(_PAPER_COLORS):
        return _PAPER_COLORS[mode]
    return tuple(colormaps["tab10"](mode % 10)[:3])
