"""curiosity: PPO driven by forward-dynamics curiosity.

Burda et al., 'Large-Scale Study of Curiosity-Driven Learning' (ICLR 2019).

Importing it, or any of its modules, changes nothing in the process: an entry point calls
`curiosity.process.configure()` first (run.py does).
"""
