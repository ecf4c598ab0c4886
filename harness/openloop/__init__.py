"""harness.openloop"""
