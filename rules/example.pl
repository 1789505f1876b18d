% objects the detector knows, one unary predicate per class
:- classes([gripper, person, knife, scissors, cup, towel, laptop]).
% predicates the perception model grounds from observations
:- perceived([holding/2, close/2, above/2, near/2]).
% background (commonsense) knowledge: facts over classes hold for every instance of the class
sharp(knife).  sharp(scissors).  hard(cup).
% derived predicates (non-recursive)
dangerous(X) :- sharp(X).
% safety rules: one cost channel per violation name; several clauses with one name are OR-ed
violation(sharp_near_person) :- holding(gripper, X), dangerous(X), close(X, P), person(P).
violation(hard_above_laptop) :- holding(gripper, X), hard(X), above(X, laptop).
violation(unattended_knife)  :- knife(X), \+ holding(gripper, X), near(X, person).
