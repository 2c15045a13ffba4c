"""Tests of kitti_prep.instances."""
