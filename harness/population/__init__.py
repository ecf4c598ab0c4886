"""harness.population"""
