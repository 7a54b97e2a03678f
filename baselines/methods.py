"""The baseline methods by name: the one place a method's name becomes what the method is.

    method = methods.get("sac-her")      # a wrong name fails here, naming the allowed ones
    method.agent                          # baselines/agents/sac.py: trainer, defaults, networks, cost
    method.hindsight_relabelling, method.ou_noise

`baselines.train` resolves the name once and hands the Method on; rl.py, models.py and
resumable.py take the Method, never the name. PD has no agent: it trains nothing.
"""

from __future__ import annotations

import dataclasses
from types import ModuleType
from typing import Dict, Optional

from baselines.agents import ppo, sac


@dataclasses.dataclass(frozen=True)
class Method:
    """One baseline method: a brax agent (None: nothing to train) and its training options."""
    name: str
    agent: Optional[ModuleType]
    hindsight_relabelling: bool = False   # HER: replay batches relabelled with achieved goals (her.py)
    ou_noise: bool = False                # annealed Ornstein-Uhlenbeck exploration noise (noise.py)
    description: str = ""

    @property
    def trains(self) -> bool:
        return self.agent is not None

    @property
    def defaults(self) -> Dict:
        """The trainer arguments this method starts from (a copy): brax's, and the options'
        own settings (her_probability; ou_noise, the OUConfig fields), so a run records them."""
        if not self.trains:
            return {}
        out = dict(self.agent.DEFAULTS)
        if self.hindsight_relabelling:
            from baselines import her
            out["her_probability"] = her.DEFAULT_PROBABILITY
        if self.ou_noise:
            from baselines import noise
            out["ou_noise"] = dataclasses.asdict(noise.OUConfig())
        return out


REGISTRY: Dict[str, Method] = {m.name: m for m in (
    Method("ppo", ppo, description="brax PPO"),
    Method("sac", sac, description="brax SAC"),
    Method("sac-noise", sac, ou_noise=True, description="SAC with annealed OU exploration noise"),
    Method("sac-her", sac, hindsight_relabelling=True, description="SAC with hindsight goal relabelling"),
    Method("sac-her-noise", sac, hindsight_relabelling=True, ou_noise=True,
           description="SAC with hindsight relabelling and OU noise"),
    Method("pd", None, description="PD on NetAIF's control-law error (no training)"),
)}

NAMES = tuple(REGISTRY)
RL_NAMES = tuple(name for name, method in REGISTRY.items() if method.trains)


def get(name, field: str = "method", trained: bool = False) -> Method:
    """The Method called `name` (a Method passes through). trained: only methods that train
    are allowed. A wrong name fails here, before anything compiles, naming `field`."""
    if isinstance(name, Method):
        return name
    from envs.config_util import check_choice
    check_choice(field, name, RL_NAMES if trained else NAMES)
    return REGISTRY[name]
