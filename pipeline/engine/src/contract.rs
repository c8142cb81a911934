//! What a stage kind reads from its inputs and what it writes: its contract.
//!
//! Every arrow between two stages is a table (`scenes`, `grasps`, …) or a declared artifact
//! (a checkpoint, a scene recipe). A kind names what it reads, required or optional, and what
//! it writes, from its validated params; the [`Plan`](crate::Plan) refuses a pipeline whose
//! stage needs something none of its inputs writes, naming the stages that could provide it.

use std::collections::BTreeMap;

use grasp_schema::TableDef;

/// One thing a kind writes: a table, with its definition, or an artifact (a checkpoint, the
/// report, a scene recipe) by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    Table(TableDef),
    Artifact(&'static str),
}

impl Output {
    /// The table's or artifact's name: its folder or file in the stage output.
    pub const fn name(&self) -> &'static str {
        match self {
            Output::Table(t) => t.name,
            Output::Artifact(a) => a,
        }
    }

    /// The table's definition, for a table.
    pub const fn table(&self) -> Option<TableDef> {
        match self {
            Output::Table(t) => Some(*t),
            Output::Artifact(_) => None,
        }
    }
}

impl From<TableDef> for Output {
    fn from(t: TableDef) -> Output {
        Output::Table(t)
    }
}

/// One thing a stage reads from its inputs, by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Read {
    /// A table or artifact name.
    pub name: &'static str,
    /// Whether the stage fails without it (else it uses it when an input has it).
    pub required: bool,
    /// The one input it must come from (e.g. `train`'s `init_from`), if any.
    pub from: Option<String>,
}

/// What a stage reads from its inputs: built by [`StageKind::reads`](crate::StageKind::reads).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Reads(pub Vec<Read>);

impl Reads {
    pub fn new() -> Reads {
        Reads::default()
    }

    /// Reads `name`, which some input must write.
    #[must_use]
    pub fn required(mut self, name: &'static str) -> Reads {
        self.0.push(Read {
            name,
            required: true,
            from: None,
        });
        self
    }

    /// Reads `name` from the input `stage`, which must write it.
    #[must_use]
    pub fn required_from(mut self, name: &'static str, stage: impl Into<String>) -> Reads {
        self.0.push(Read {
            name,
            required: true,
            from: Some(stage.into()),
        });
        self
    }

    /// Reads `name` when an input writes it.
    #[must_use]
    pub fn optional(mut self, name: &'static str) -> Reads {
        self.0.push(Read {
            name,
            required: false,
            from: None,
        });
        self
    }
}

/// The tables and artifacts a planned stage reads and writes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Contract {
    pub reads: Vec<Read>,
    /// Everything its kind can write ([`StageKind::WRITES`](crate::StageKind::WRITES)).
    pub writes: &'static [Output],
}

impl Contract {
    /// Whether the stage writes `name`.
    pub fn provides(&self, name: &str) -> bool {
        self.writes.iter().any(|o| o.name() == name)
    }

    /// The table `name`, if the stage writes it as a table.
    pub fn table(&self, name: &str) -> Option<TableDef> {
        self.writes
            .iter()
            .filter_map(Output::table)
            .find(|t| t.name == name)
    }
}

/// The first required read of `contract` that none of `inputs` (name → contract) writes, as
/// the message of a validation error; `others` (stage name → its contract and kind) are the
/// pipeline's other stages, to say which could provide it.
pub(crate) fn unmet(
    contract: &Contract,
    inputs: &BTreeMap<&str, &Contract>,
    others: &BTreeMap<&str, (&Contract, &'static str)>,
    kinds_writing: impl Fn(&str) -> Vec<&'static str>,
) -> Option<String> {
    let kinds_that_do = |name: &str| {
        let kinds = kinds_writing(name);
        if kinds.is_empty() {
            "no stage kind writes it".to_owned()
        } else {
            format!("kinds that do: {}", ticked(kinds))
        }
    };
    for r in &contract.reads {
        let Some(from) = &r.from else { continue };
        match (inputs.get(from.as_str()), others.get(from.as_str())) {
            (None, _) => {
                return Some(format!(
                    "reads `{}` from `{from}`, which is not one of its inputs",
                    r.name
                ));
            }
            (Some(c), other) if !c.provides(r.name) => {
                let kind = other.map_or(String::new(), |(_, k)| format!(", a `{k}` stage,"));
                return Some(format!(
                    "reads `{}` from `{from}`, but `{from}`{kind} does not write it ({})",
                    r.name,
                    kinds_that_do(r.name)
                ));
            }
            _ => {}
        }
    }
    let need = contract
        .reads
        .iter()
        .find(|r| r.required && !inputs.values().any(|c| c.provides(r.name)))?;
    let have = if inputs.is_empty() {
        "it has no inputs".to_owned()
    } else {
        format!("none of its inputs ({}) writes it", ticked(inputs.keys()))
    };
    let providers: Vec<String> = others
        .iter()
        .filter(|(_, (c, _))| c.provides(need.name))
        .map(|(n, (_, k))| format!("`{n}` ({k})"))
        .collect();
    let hint = if providers.is_empty() {
        format!(
            "no stage of this pipeline writes it; {}",
            kinds_that_do(need.name)
        )
    } else {
        format!("add one of {} to its inputs", providers.join(", "))
    };
    Some(format!("reads `{}`, but {have}: {hint}", need.name))
}

/// `` `a`, `b` ``.
fn ticked(names: impl IntoIterator<Item = impl std::fmt::Display>) -> String {
    names
        .into_iter()
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unmet_read_names_the_table_the_inputs_and_the_providers() {
        let contract = |reads: Reads, writes: &'static [Output]| Contract {
            reads: reads.0,
            writes,
        };
        let train = contract(
            Reads::new()
                .required("scenes")
                .required("splits")
                .optional("checkpoint"),
            &[Output::Table(grasp_schema::METRICS)],
        );
        let sim = contract(Reads::new(), &[Output::Table(grasp_schema::SCENES)]);
        let split = contract(
            Reads::new().required("scenes"),
            &[Output::Table(grasp_schema::SPLITS)],
        );
        let inputs = BTreeMap::from([("sim", &sim)]);
        let others = BTreeMap::from([
            ("sim", (&sim, "simulate")),
            ("sim_splits", (&split, "split")),
        ]);
        let msg = unmet(&train, &inputs, &others, |_| vec![]).unwrap();
        assert_eq!(
            msg,
            "reads `splits`, but none of its inputs (`sim`) writes it: add one of `sim_splits` (split) to its inputs"
        );
        let inputs = BTreeMap::from([("sim", &sim), ("s", &split)]);
        assert_eq!(unmet(&train, &inputs, &others, |_| vec![]), None);
        let msg = unmet(&train, &BTreeMap::new(), &BTreeMap::new(), |t| {
            if t == "scenes" {
                vec!["ingest", "simulate"]
            } else {
                vec![]
            }
        })
        .unwrap();
        assert_eq!(
            msg,
            "reads `scenes`, but it has no inputs: no stage of this pipeline writes it; kinds that do: `ingest`, `simulate`"
        );
        let init = contract(
            Reads::new().required_from("checkpoint", "sim"),
            &[Output::Table(grasp_schema::METRICS)],
        );
        let inputs = BTreeMap::from([("sim", &sim)]);
        assert_eq!(
            unmet(&init, &inputs, &others, |_| vec!["train", "search"]).unwrap(),
            "reads `checkpoint` from `sim`, but `sim`, a `simulate` stage, does not write it (kinds that do: `train`, `search`)"
        );
        assert_eq!(
            unmet(&init, &BTreeMap::new(), &others, |_| vec![]).unwrap(),
            "reads `checkpoint` from `sim`, which is not one of its inputs"
        );
    }
}
