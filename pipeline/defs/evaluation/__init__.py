"""Evaluation on the held-out synthetic test set (true camera paths known)."""
