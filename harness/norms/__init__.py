"""harness.norms"""
