"""Data: the class table, an analytic test scene, and (later) the synthetic world and KITTI."""
