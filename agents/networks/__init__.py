"""The networks: actors by name (:mod:`~agents.networks.actors`: the registry, the built-in
MLP, MLP-SN, LipsNet-G and LipsNet-L, and the hook for your own) and TD3's twin critic
(:mod:`~agents.networks.critics`)."""
