"""Every pretrained file ulrzoo knows, and where to find it offline.

- ``registry``: key -> WeightSpec (file names, what it is, which config uses it, where to get it);
- ``lookup``: ``find_weight`` / ``locate`` (weights_dir, torch hub's cache, the Hugging Face cache; never the
  network), the ``${ulrzoo_weight:KEY}`` resolver, ``needed_weights``;
- ``ulrzoo weights [overrides...]`` (``__main__``): the files a run needs; ``all=true`` the registry.

The check a run makes before it trains is ``ulrzoo.config.validation.check_weights`` (it reads the run's plan).
"""

from ulrzoo.core.io import sha256_file as sha256_of  # noqa: F401
from ulrzoo.weights.lookup import (  # noqa: F401
    Located,
    WeightNeed,
    default_weights_dir,
    find_weight,
    hf_hub_cache,
    locate,
    needed_weights,
    resolve_weight_path,
    torch_hub_dir,
    weight_settings,
)
from ulrzoo.weights.registry import REGISTRY, WeightSpec, known_keys, spec_for  # noqa: F401
