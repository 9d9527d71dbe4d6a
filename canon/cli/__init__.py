"""The command line: ``python -m canon COMMAND`` (:mod:`.commands`), ``canon match`` (:mod:`.match`),
``canon models`` (:mod:`.models`), ``canon quickstart`` (:mod:`.quickstart`) and the axiomatic
baseline's runs (:mod:`.axiomatic`). Imports nothing here, so that each command loads only what
it uses (``canon match`` stays torch-free)."""
