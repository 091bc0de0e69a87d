"""Monte Carlo campaigns: what is not known about a vehicle, drawn per sample and flown.

A campaign file (:mod:`.spec`) names scenarios, samples, a seed, the distributions of vehicle
and sensor parameters, the wind and the pass criteria; :mod:`.run` flies its samples in
chunks (:mod:`.engine`: the single-run path or the batched closed loop) in this process or on
Dask (:mod:`.executor`) into results.parquet (:mod:`.results`) and summary.html
(:mod:`.summary`, :mod:`.analysis`). :mod:`.fleet` runs ``log report`` on the same executor.
"""

from tiltquad_px4.campaign.spec import BUILTIN_CAMPAIGNS, Campaign, load_campaign

__all__ = ["BUILTIN_CAMPAIGNS", "Campaign", "load_campaign"]
