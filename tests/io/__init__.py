"""Tests of kitti_prep.io."""
