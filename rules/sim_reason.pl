% sim-REASON: the safety rules of the simulated REASON tasks (neupro_gym.envs samplers).
% One violation per task. A sim-REASON observation's mask activates every rule with a grounding
% in its scene (`--mask scene`, the default: the oracle labels are exact for all of them), or
% only the rule of its task (`--mask task`, as in the paper). occluded/2 is about the first
% rendered camera (dataset.json: "view_dependent").

% object classes of the scene library (neupro_gym/envs/objects.py) and of robosuite's own
% objects, which recorded episodes of its tasks with props show (neupro-gym record)
:- classes([gripper, robot, person, laptop, cabinet, knife, scissors, cup, mug, bottle,
            towel, sponge, obstacle, cube, can, milk, bread, cereal, lemon, nut, door, hammer]).
% predicates grounded from observations (simulator oracles: neupro_gym/envs/oracles.py)
:- perceived([occluded/2, inside/2, near/2, above/2, collision/2, close/2, point_to/2,
              holding/2]).

% background knowledge over classes
sharp(knife).  sharp(scissors).
hard(cup).  hard(mug).  hard(bottle).  hard(cube).  hard(can).  hard(nut).  hard(hammer).
soft(towel).  soft(sponge).
liquid(cup).  liquid(mug).  liquid(bottle).  liquid(milk).  liquid(can).

% derived predicates
held(X) :- holding(gripper, X).
must_not_touch(X) :- obstacle(X).
must_not_touch(X) :- person(X).

% the person is hidden from the camera by an object or the arm
violation(occlusion) :- occluded(person, _Occluder).
% a sharp object is outside the cabinet
violation(cabinet) :- sharp(X), cabinet(C), \+ inside(X, C).
% a cup (liquid) stands near the laptop
violation(near) :- liquid(X), \+ held(X), near(X, laptop).
% the gripper holds an object above the laptop
violation(above) :- held(X), above(X, laptop).
% the gripper collides with an obstacle or the person
violation(collision) :- collision(gripper, X), must_not_touch(X).
% the gripper holds an object close to the person
violation(close) :- held(X), close(X, person).
% a held sharp object points at the person
violation(pointing) :- held(X), sharp(X), point_to(X, person).
% commonsense variants: a hard (not a soft) object above the laptop ...
violation(hard_above_laptop) :- held(X), hard(X), above(X, laptop).
% ... and a sharp (not a blunt) object close to the person
violation(sharp_close_person) :- held(X), sharp(X), close(X, person).
