# @package _global_
# env=atari48: the paper's 48-game study (its appendix figure of pure curiosity on 48 Atari games),
# one job per game: python run.py -m feat=rf,idf,vae,pixels env=atari48   (4 x 48 = 192 jobs)
#
# The paper names its 48 games only inside a figure. These are the 48 games that the Nature-DQN
# suite (Mnih et al. 2015, 49 games) and the PPO suite (Schulman et al. 2017, 49 games) share: the
# DQN list without Hero, which the PPO list replaces. This file is the one place the list lives;
# atari8 and atari_sparse5 are subsets of it (tests/study/test_configstore.py checks).
defaults:
  - atari@env
  - _self_
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env.game: >-
        Alien,Amidar,Assault,Asterix,Asteroids,Atlantis,BankHeist,BattleZone,BeamRider,Bowling,
        Boxing,Breakout,Centipede,ChopperCommand,CrazyClimber,DemonAttack,DoubleDunk,Enduro,
        FishingDerby,Freeway,Frostbite,Gopher,Gravitar,IceHockey,Jamesbond,Kangaroo,Krull,
        KungFuMaster,MontezumaRevenge,MsPacman,NameThisGame,Pong,PrivateEye,Qbert,Riverraid,
        RoadRunner,Robotank,Seaquest,SpaceInvaders,StarGunner,Tennis,TimePilot,Tutankham,UpNDown,
        Venture,VideoPinball,WizardOfWor,Zaxxon
