"""cfrs: cascaded fuzzy reward systems for deep-RL path planning of textile robot arms."""

__version__ = "0.1.0"
