"""balancin_sim: seesaw physics, PID controller, reference profiles (pure cores) and the ground-
truth node.
"""
