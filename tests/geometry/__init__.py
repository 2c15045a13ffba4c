"""Tests of kitti_prep.geometry."""
