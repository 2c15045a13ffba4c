"""Tests of kitti_prep.evaluate."""
