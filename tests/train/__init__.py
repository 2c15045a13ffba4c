"""Tests of kitti_prep.train."""
