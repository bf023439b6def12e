"""Fine-tuning: expert trajectories exported through the agent's own prompt builder, SFT with TRL, merging.

``export`` needs only plugnav's core install; ``sft`` and ``merge`` need the ``train`` extra
(``pip install 'plugnav[hf,train]'``): TRL, peft and datasets, imported inside the functions that use them.
"""
