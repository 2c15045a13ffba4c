"""Tests of kitti_prep.export."""
