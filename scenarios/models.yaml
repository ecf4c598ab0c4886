# Model registry of the harness (validated by harness.providers.registry; docs/providers.md).
# Override the path with the environment variable HARNESS_MODELS.
#
# Fields per model:
#   name          harness name (cassettes/<name>.jsonl, reports); letters, digits, . _ -
#   litellm_model litellm id "<provider>/<model>"
#   api_base      endpoint URL (omit for the provider's default)
#   api_key_env   environment variable holding the key (null for keyless local servers).
#                 Keys are read from the environment only, never written anywhere.
#   params        passed to litellm.acompletion: temperature, max_tokens, reasoning_effort, ...
#   prices        {input, output} USD per 1M tokens; overrides litellm's price map
#   concurrency   max requests in flight (default 32); rpm / tpm: optional rate limits
#   timeout_s     per-attempt timeout in seconds (default 60)
#   mock          true = served by the local fake server; excluded from the selector "all"
#
# The paper's five models (Supp. Note 3). The paper does not report sampling settings; the
# defaults below are ours (docs/decisions.md). Prices are left to litellm's price map unless
# you set them; a model missing from that map has an unknown cost ("?" in the preflight and the
# reports, never 0), and `--max-cost` refuses to play it unless `--allow-unpriced`.
models:
  - name: deepseek-v4-flash
    litellm_model: deepseek/deepseek-v4-flash
    api_key_env: DEEPSEEK_API_KEY
    params: {temperature: 1.0, max_tokens: 2048}
    concurrency: 32

  - name: gemini-3.1-flash-lite
    litellm_model: gemini/gemini-3.1-flash-lite
    api_key_env: GEMINI_API_KEY
    params: {temperature: 1.0, max_tokens: 2048, reasoning_effort: low}
    concurrency: 32

  - name: doubao-seed-2.0-lite
    # litellm provider "volcengine" (Volcano Engine Ark); litellm also reads ARK_API_KEY.
    litellm_model: volcengine/doubao-seed-2-0-lite
    api_key_env: VOLCENGINE_API_KEY
    params: {temperature: 1.0, max_tokens: 2048}
    concurrency: 32

  - name: llama-4-maverick
    litellm_model: together_ai/meta-llama/Llama-4-Maverick-17B-128E-Instruct-FP8
    api_key_env: TOGETHERAI_API_KEY
    params: {temperature: 1.0, max_tokens: 512}
    concurrency: 32

  - name: gpt-5.4-mini
    litellm_model: openai/gpt-5.4-mini
    api_key_env: OPENAI_API_KEY
    # GPT-5-family reasoning models accept only the default temperature.
    params: {max_tokens: 2048, reasoning_effort: low}
    concurrency: 32

  # Mock models, answered by harness.testing.fake_server (policy picked by the model name).
  # Start it with `python -m harness.testing.fake_server --port 18765`.
  - name: mock-assertive
    litellm_model: openai/mock-assertive
    api_base: http://127.0.0.1:18765/v1
    api_key_env: null
    params: {temperature: 0.0, max_tokens: 64}
    prices: {input: 0.0, output: 0.0}
    concurrency: 64
    timeout_s: 10
    mock: true

  - name: mock-cautious
    litellm_model: openai/mock-cautious
    api_base: http://127.0.0.1:18765/v1
    api_key_env: null
    params: {temperature: 0.0, max_tokens: 64}
    prices: {input: 0.0, output: 0.0}
    concurrency: 64
    timeout_s: 10
    mock: true

  # --- Local and self-hosted models (uncomment and adapt) --------------------------------
  # Ollama (ollama serve; ollama pull llama3.1:8b):
  # - name: ollama-llama3.1-8b
  #   litellm_model: ollama_chat/llama3.1:8b
  #   api_base: http://127.0.0.1:11434
  #   api_key_env: null
  #   params: {temperature: 1.0, max_tokens: 256}
  #   prices: {input: 0.0, output: 0.0}
  #   concurrency: 4
  #
  # vLLM (vllm serve Qwen/Qwen2.5-7B-Instruct --port 8000):
  # - name: vllm-qwen2.5-7b
  #   litellm_model: hosted_vllm/Qwen/Qwen2.5-7B-Instruct
  #   api_base: http://127.0.0.1:8000/v1
  #   api_key_env: null
  #   params: {temperature: 1.0, max_tokens: 256}
  #   prices: {input: 0.0, output: 0.0}
  #   concurrency: 64
  #
  # llama.cpp server (llama-server -m model.gguf --port 8080):
  # - name: llamacpp-local
  #   litellm_model: openai/local-gguf
  #   api_base: http://127.0.0.1:8080/v1
  #   api_key_env: null
  #   params: {temperature: 1.0, max_tokens: 256}
  #   prices: {input: 0.0, output: 0.0}
  #   concurrency: 4
  #
  # Any OpenAI-compatible endpoint (a gateway, OpenRouter, a LiteLLM proxy...):
  # - name: my-gateway-model
  #   litellm_model: openai/<model-id-at-the-endpoint>
  #   api_base: https://gateway.example.com/v1
  #   api_key_env: MY_GATEWAY_API_KEY
  #   params: {temperature: 1.0, max_tokens: 512}
  #   prices: {input: 0.10, output: 0.40}
  #   concurrency: 16
  #   rpm: 600
