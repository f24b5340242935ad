"""(to be written)

TEMPORARY on branch l-tests: the entry point exported from the subpackage, as l-characterise's
``__init__`` does; drop this file's change in favour of l-characterise's when merging."""

from ripcli.characterise.fitting import CharacteriseConfig, characterise

__all__ = ["characterise", "CharacteriseConfig"]
