# The paper's VLM judge over an OpenAI-compatible chat-completions endpoint (ulrzoo.privacy.vlm).
_target_: ulrzoo.privacy.vlm.VLMEvaluator
base_url: http://127.0.0.1:8000/v1
model: gpt-4o
api_key_env: OPENAI_API_KEY    # the variable's name; its value is never logged or written
timeout: 60.0                  # seconds per request, all of it: connect, headers and the whole answer
max_retries: 5                 # after the first try, on 429 / 5xx / timeouts / refused connections
backoff: 1.0                   # seconds before the first retry, doubled each time (Retry-After wins)
max_in_flight: 4               # concurrent requests
max_tokens: 16
max_response_bytes: 4000000    # a larger answer is refused, not cached (a yes/no is < 1 kB)
prompts: [original, readability]   # the paper's prompts (evaluator.vlm.prompts=original,readability)
cache_dir: null                # default OUT/vlm_cache
