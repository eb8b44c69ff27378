"""Optional visualisation of the helicopter (report §3.4, Figure 9).

Importing this package is cheap: Pillow (for :func:`draw_frame`) and pygame (for :class:`HumanWindow`) are
imported only when used, and a missing one raises :class:`gymnasium.error.DependencyNotInstalled` naming
the fix, ``pip install "sb3-pilco[render]"``.
"""

from heli_gym.rendering.frame import draw_frame
from heli_gym.rendering.window import HumanWindow

__all__ = ["draw_frame", "HumanWindow"]
