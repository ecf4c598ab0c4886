"""The run kernel below both loops (DESIGN "One kernel for every experiment"; issue 30).

What every experiment shares, defined once: :mod:`harness.runs.llm` (how LLM policies reach
their models: one :class:`~harness.runs.llm.LLMConfig`, the one place a provider client is
built). The open loop (:mod:`harness.openloop`) and the closed loop (:mod:`harness.closedloop`)
sit above it; it imports neither.
"""
