"""OpenSim's motion files in: Storage files (:mod:`.storage`), force plates and ExternalLoads
(:mod:`.forces`), coordinate mappings (:mod:`.mapping`, shipped TOML in ``maps/``) and the model
trajectory they make (:mod:`.trajectory`)."""
