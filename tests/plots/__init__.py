"""Tests of kitti_prep.plots."""
