"""Test and benchmark fixtures that write valid inputs on disk (no network, no real data).

``egofusion.testing.kitti_fixture`` writes KITTI-odometry-layout sequences, tiny or real-sized;
the test suite and ``egofusion-bench`` both import it directly (no conftest indirection).
"""
