"""Colours of the page, colour-blind safe: vehicle categories and lane-change reasons
from the Okabe-Ito palette, speeds on matplotlib's cividis map (readable with every
common colour-vision deficiency and in greyscale)."""

from __future__ import annotations

CATEGORY_COLOURS = {
    "human": "#0072B2",     # blue
    "cav": "#E69F00",       # orange
    "routed": "#CC79A7",    # reddish purple: a vehicle on route 'ramp' (either class)
    "incident": "#000000",  # black
}
"""Fill of a vehicle when colouring by class; a vehicle routed to the off-ramp is 'routed'
whatever its class (a routed vehicle that failed is through traffic again: its class)."""
REASON_COLOURS = {
    "speed": "#009E73",       # bluish green
    "mandatory": "#D55E00",   # vermillion
    "downstream": "#56B4E9",  # sky blue
}
"""Ring and arrow of a lane change, by the dominant term of its incentive."""
SPEED_STOPS = 11
"""Samples of the cividis map the page interpolates linearly (0 to v0 m/s)."""


def speed_colours() -> list[str]:
    """SPEED_STOPS hex colours of cividis from slow (dark blue) to v0 (yellow)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    cmap = colormaps["cividis"]
    return [to_hex(cmap(i / (SPEED_STOPS - 1))) for i in range(SPEED_STOPS)]
