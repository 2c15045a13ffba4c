"""Tests of the reliability of builds: bad inputs, faults, kills, executors, reruns."""
