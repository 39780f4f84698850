"""The codes of the lane-change models as the controller reads them (defined, with every
other name whose index is a compiled code, in ``neolane.codes``).

Adding a model: its file in controller/, its name in ``codes.LANE_CHANGE_MODELS``, its
branch in ``controller.models.local_incentive`` (docs/architecture.md).
"""

from neolane.codes import LANE_CHANGE_MODELS, MOBIL, MOBIL_KEEP_RIGHT  # noqa: F401
