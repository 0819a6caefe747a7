"""Optional live views of a :class:`surgical_cut.Simulation`, without ROS.

``FoxgloveView`` serves the tissue, the tool, the contact force and the frame timings to the
Foxglove app over the Foxglove SDK's WebSocket server (``pip install foxglove-sdk``). Importing
this package never imports the SDK: a view does when it is made. ``style`` holds what every
view draws alike (colours, tool states), for the ROS node's markers too.
"""

from .foxglove_view import TOPICS, FoxgloveView
from .style import CUT_RGBA, TISSUE_RGBA

__all__ = ["FoxgloveView", "TOPICS", "TISSUE_RGBA", "CUT_RGBA"]
