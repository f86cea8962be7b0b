# env=miniworld env.task=<Task>: a Farama MiniWorld task, first-person 84x84 gray, stack of 4, with
# the task's own reward, actions and time limit: Hallway, OneRoom, TMaze, YMaze, FourRooms, Maze,
# Sidewalk, ... (an unknown task is refused with the list). env.domain_rand=true randomises
# textures and lighting per episode. The paper's 9-room maze and noisy TV are env=maze.
defaults:
  - /schema/env/miniworld@_here_
  - _self_
