# dial-ppo: PPO-Lagrangian with the true cost on CartPole swing-up and MountainCar (issue 5 acceptance runs).
dial_add_example(dial-ppo SOURCES main.cpp)
