-- Slice data of a search: every complete trial's value of each searched parameter against its
-- objective (grasp_search::slices computes the same), for one scatter plot per parameter.
--
-- Input: `trials`. Output: one row per study, param and complete trial: kind (float, int or
-- categorical), value (a number; for categoricals the choice's index), label (the value as
-- text) and objective.
WITH rows AS (
  SELECT study, trial_id, objective, unnest(params) AS p
  FROM trials
  WHERE state = 'complete' AND objective IS NOT NULL
)
SELECT study, p['name'] AS param, p['kind'] AS kind, trial_id, p['value'] AS value,
       p['label'] AS label, objective
FROM rows
ORDER BY study, param, trial_id
