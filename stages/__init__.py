"""Stage code, in three layers (docs/engine.md, "Layers of stages/"):

* domain libraries, which import neither the engine nor the CLI: ``readers``, ``features``,
  ``geometry``, ``body``, ``xpose``, ``models``, ``training``, ``shards``, ``evaluation``,
  ``preview`` (rendering), ``synth``, ``export``; ``report`` reads a workspace through the engine;
* stage modules, thin wrappers over them: ``datasets`` (one module per raw dataset) and ``steps``;
* command modules: ``cli`` (the command table and the commands), which parse arguments and call
  the other two.
"""
