-- Optimisation history of a search: every trial in id order with its objective and the best
-- objective so far (grasp_search::optimization_history computes the same).
--
-- Input: `trials` (grasp-search's search stage; one row per trial). Output: one row per
-- study and trial: state, objective (NULL unless complete), best_so_far (the best objective of
-- the complete trials up to and including this one, by the study's direction; NULL before
-- the first complete trial).
SELECT study, trial_id, state, objective,
       CASE WHEN direction = 'minimize'
            THEN min(objective) OVER (PARTITION BY study ORDER BY trial_id
                                      ROWS BETWEEN UNBOUNDED PRECEDING AND CURRENT ROW)
            ELSE max(objective) OVER (PARTITION BY study ORDER BY trial_id
                                      ROWS BETWEEN UNBOUNDED PRECEDING AND CURRENT ROW)
       END AS best_so_far
FROM trials
ORDER BY study, trial_id
