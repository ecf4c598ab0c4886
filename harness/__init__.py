"""harness: evaluate LLM agents in the pedestrian-vehicle dynamic game of
"Learning social norms enhances compatibility in dynamic human-AI coordination"."""

__version__ = "0.1.0"
