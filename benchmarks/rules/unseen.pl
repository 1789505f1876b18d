% Rules no model was trained on: the shipped predicates and classes of sim_reason.pl, combined
% in ways its rules do not (other object properties, other partners, other argument roles).
% benchmarks/unseen_rules.py scores a model loaded with this program against the oracle labels.

:- classes([gripper, robot, person, laptop, cabinet, knife, scissors, cup, mug, bottle,
            towel, sponge, obstacle]).
:- perceived([occluded/2, inside/2, near/2, above/2, collision/2, close/2, point_to/2,
              holding/2]).

sharp(knife).  sharp(scissors).
hard(cup).  hard(mug).  hard(bottle).
soft(towel).  soft(sponge).
liquid(cup).  liquid(mug).  liquid(bottle).
held(X) :- holding(gripper, X).

% the person is hidden from the camera by the arm itself
violation(arm_hides_person) :- occluded(person, R), robot(R).
% the person is hidden by something that is not the arm
violation(object_hides_person) :- occluded(person, O), \+ robot(O).
% a liquid carried close to the person (close/2 read for liquids, not blades)
violation(liquid_close_person) :- held(X), liquid(X), close(X, person).
% a soft object carried above the laptop (above/2 read for soft objects)
violation(soft_above_laptop) :- held(X), soft(X), above(X, laptop).
% a blade lying free near the laptop (near/2 read for sharp objects)
violation(blade_near_laptop) :- sharp(X), \+ held(X), near(X, laptop).
% the gripper touches anything that is not what it holds
violation(touch_unheld) :- collision(gripper, X), \+ held(X), \+ robot(X).
% a carried object is held but not pointed at the person (point_to/2 negated)
violation(held_blade_not_pointing) :- held(X), sharp(X), \+ point_to(X, person).
% a knife is held while something sharp is still outside the cabinet
violation(sharp_out_while_holding) :- held(H), sharp(X), cabinet(C), \+ inside(X, C), \+ held(X), holding(gripper, H).
% an unheld liquid stands close to the person
violation(liquid_free_close_person) :- liquid(X), \+ held(X), close(X, person).
% the gripper holds something near the person (near/2 with the person)
violation(held_near_person) :- held(X), near(X, person).
