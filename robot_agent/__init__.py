"""The robot side of the fleet elevator broker: perception for taking an elevator.

- `robot_agent.pointmap`, `robot_agent.freespace`: point-cloud floor maps (format, voxel
  filter, maps from scans) and the free space their rays saw;
- `robot_agent.nearest`, `robot_agent.icp`, `robot_agent.consistency`: ICP localisation
  against a map (paper eq. (3); point-to-point or point-to-line) and its see-through check;
- `robot_agent.relocalise`: recovery of a lost pose within a floor;
- `robot_agent.scan`, `robot_agent.radish`: lasers and their real logs (CARMEN);
- `robot_agent.elevator_geometry`, `robot_agent.door_state`: door rectangles, door state,
  car occupancy (paper Sections 2.4, 4.2);
- `robot_agent.geometry`, `robot_agent.lidar_sim`, `robot_agent.survey`: floor geometry and a
  simulated Hokuyo UTM-30LX;
- `robot_agent.floor_maps`, `robot_agent.localiser`, `robot_agent.senses`: a simulated
  robot's perception in the loop (the site's maps built once, laser, odometry, ICP pose,
  door watcher), called by the agent at the scan rate;
- `robot_agent.grid`, `robot_agent.planner`, `robot_agent.motion`: occupancy grids, A*, the
  simulated differential-drive base, its odometry and path follower (docs/missions.md);
- `robot_agent.mission`: mission files and their legs; `robot_agent.altimeter`: the
  simulated barometer and IMU and the vertical filter;
- `robot_agent.eval_door`, `robot_agent.eval_radish`, `robot_agent.reports`: the evaluations;
- `robot_agent.cli`: the ``maps`` and ``evaluate`` sub-commands of ``elevator-broker``.

Errors derive from `robot_agent.errors.RobotAgentError`. Importing this package does nothing;
the kernel modules point numba's cache at the user's cache folder (`robot_agent.numba_cache`).
"""
