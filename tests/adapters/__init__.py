"""Tests of kitti_prep.adapters."""
