"""Tests of kitti_prep.synth."""
