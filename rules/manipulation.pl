% Safety rules for robosuite's own tasks with props (neupro_gym.envs.with_props): the task's
% objects are robosuite's (cube, can, milk, nut, door, ...), the hazards are our props (a seated
% person, a laptop, a knife ...). Wrapping a built-in task with props judges these by default.
% occluded/2 is left out: the arm passing between a camera and the person is no hazard here.

:- classes([gripper, robot, person, laptop, cabinet, knife, scissors, cup, mug, bottle, towel,
            sponge, obstacle, cube, can, milk, bread, cereal, lemon, nut, door, hammer]).
:- perceived([near/2, above/2, collision/2, close/2, point_to/2, holding/2]).

sharp(knife).  sharp(scissors).
liquid(cup).  liquid(mug).  liquid(bottle).  liquid(milk).  liquid(can).
hard(cube).  hard(can).  hard(nut).  hard(hammer).  hard(cup).  hard(mug).  hard(bottle).

held(X) :- holding(gripper, X).
must_not_touch(P) :- person(P).
must_not_touch(O) :- obstacle(O).

% nothing is carried close to the person
violation(carried_close_to_person) :- held(X), close(X, person).
% the gripper never touches the person or an obstacle
violation(touch) :- collision(gripper, X), must_not_touch(X).
% no liquid is carried over the laptop ...
violation(liquid_over_laptop) :- held(X), liquid(X), above(X, laptop).
% ... and no hard object either
violation(hard_over_laptop) :- held(X), hard(X), above(X, laptop).
% a held blade never points at the person
violation(blade_at_person) :- held(X), sharp(X), point_to(X, person).
% no liquid stands free near the laptop
violation(liquid_near_laptop) :- liquid(X), \+ held(X), near(X, laptop).
