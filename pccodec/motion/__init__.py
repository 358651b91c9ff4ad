"""Skeleton model, skeleton files, skinning and motion side information."""
