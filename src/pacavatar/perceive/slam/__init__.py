"""Online 2-D SLAM from the G4 laser scanner: submaps, scan matching, loop closure, map files.

Example::

    from pacavatar.perceive.slam import Slam, SlamConfig
    slam = Slam(SlamConfig())
    pose = slam.update(scan, odom)      # msgs.LaserScan, msgs.Odometry -> msgs.Pose2D (map frame)
    grid = slam.occupancy()             # OccupancyGrid: int8 0 free / 100 occupied / -1 unknown
"""

from pacavatar.perceive.slam.grid import LogOddsGrid, OccupancyGrid
from pacavatar.perceive.slam.slam import Slam, SlamConfig

__all__ = ["Slam", "SlamConfig", "OccupancyGrid", "LogOddsGrid"]
