"""neolane: NEO lane-change control for CAVs and a fast batched highway microsimulator.

Importing the package is cheap: the compiled engine loads on first use
(``neolane.engine``), plotting and optional backends only when called.
"""

__version__ = "0.1.0"
