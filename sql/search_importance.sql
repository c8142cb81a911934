-- Parameter importance of a search: a first-order variance split over binned marginals
-- (grasp_search::param_importance computes the same). Over the complete trials, each
-- parameter's values are binned (categoricals: one bin per choice; numeric: NTILE(4) by value,
-- then trial id) and eta_squared = Σ_bins n_b (mean_b − mean)² / Σ_trials (y − mean)² is the
-- share of the objective's variance the bin means explain; importance is eta_squared
-- normalised to sum to 1 per study. Interactions are not separated and few trials per bin
-- inflate eta_squared: read it as a ranking.
--
-- Input: `trials`. Output: one row per study and param, most important first.
WITH rows AS (
  SELECT study, trial_id, objective, unnest(params) AS p
  FROM trials
  WHERE state = 'complete' AND objective IS NOT NULL
),
vals AS (
  SELECT study, trial_id, objective, p['name'] AS name, p['kind'] AS kind, p['value'] AS value
  FROM rows
),
tiles AS (
  SELECT study, trial_id, objective, name, kind, value,
         ntile(4) OVER (PARTITION BY study, name ORDER BY value, trial_id) AS tile
  FROM vals
),
binned AS (
  SELECT study, name, objective,
         CASE WHEN kind = 'categorical' THEN CAST(value AS BIGINT) ELSE CAST(tile AS BIGINT) END AS bin
  FROM tiles
),
overall AS (
  SELECT study, name, avg(objective) AS y_mean FROM binned GROUP BY study, name
),
total AS (
  SELECT b.study, b.name, sum((b.objective - o.y_mean) * (b.objective - o.y_mean)) AS ss_total
  FROM binned b JOIN overall o ON o.study = b.study AND o.name = b.name
  GROUP BY b.study, b.name
),
bins AS (
  SELECT study, name, bin, count(*) AS n, avg(objective) AS y_bin
  FROM binned GROUP BY study, name, bin
),
btw AS (
  SELECT b.study, b.name, sum(b.n * (b.y_bin - o.y_mean) * (b.y_bin - o.y_mean)) AS ss_between
  FROM bins b JOIN overall o ON o.study = b.study AND o.name = b.name
  GROUP BY b.study, b.name
),
eta AS (
  SELECT t.study, t.name,
         CASE WHEN t.ss_total > 0 THEN w.ss_between / t.ss_total ELSE 0.0 END AS eta_squared
  FROM total t JOIN btw w ON w.study = t.study AND w.name = t.name
)
SELECT study, name AS param, eta_squared,
       CASE WHEN sum(eta_squared) OVER (PARTITION BY study) > 0
            THEN eta_squared / sum(eta_squared) OVER (PARTITION BY study)
            ELSE 0.0 END AS importance
FROM eta
ORDER BY study, importance DESC, param
