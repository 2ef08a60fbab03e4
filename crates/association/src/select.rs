//! Choosing an associator by configuration: what a run configuration or a command line holds.

use serde::{Deserialize, Serialize};

use crate::{
    AssociationError, Associator, Jcbb, JcbbConfig, KnownCorrespondences, NearestNeighbour,
    NnConfig,
};

/// Which associator a run uses, with its configuration. Serialised with a `kind` tag:
/// `{"kind": "jcbb", "node_budget": 5000}` (missing fields take the paper's values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum AssociatorConfig {
    /// [`KnownCorrespondences`]: ground-truth identities (simulation).
    Known,
    /// [`NearestNeighbour`].
    Nn(NnConfig),
    /// [`Jcbb`].
    Jcbb(JcbbConfig),
}

impl AssociatorConfig {
    /// The names [`from_name`](Self::from_name) accepts, which are also the associators'
    /// [`Associator::name`]s.
    pub const NAMES: [&'static str; 3] = ["known", "nn", "jcbb"];

    /// The associator called `name`, with the paper's configuration.
    ///
    /// # Errors
    /// [`AssociationError::Input`] for an unknown name, listing the choices.
    pub fn from_name(name: &str) -> Result<Self, AssociationError> {
        match name {
            "known" => Ok(Self::Known),
            "nn" => Ok(Self::Nn(NnConfig::paper())),
            "jcbb" => Ok(Self::Jcbb(JcbbConfig::paper())),
            other => Err(AssociationError::Input(format!(
                "unknown associator `{other}`; choose one of {}",
                Self::NAMES.join(", ")
            ))),
        }
    }

    /// Builds the associator.
    ///
    /// # Errors
    /// [`AssociationError::Config`] when the configuration is invalid.
    pub fn build(&self) -> Result<Box<dyn Associator>, AssociationError> {
        Ok(match *self {
            Self::Known => Box::new(KnownCorrespondences),
            Self::Nn(c) => Box::new(NearestNeighbour::new(c)?),
            Self::Jcbb(c) => Box::new(Jcbb::new(c)?),
        })
    }
}

impl Default for AssociatorConfig {
    /// JCBB with the paper's configuration.
    fn default() -> Self {
        Self::Jcbb(JcbbConfig::paper())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_build_the_associators_that_answer_to_them() {
        for name in AssociatorConfig::NAMES {
            let built = AssociatorConfig::from_name(name).expect("known name").build().expect("ok");
            assert_eq!(built.name(), name);
        }
        let e = AssociatorConfig::from_name("icp");
        assert!(matches!(&e, Err(AssociationError::Input(m)) if m.contains("known, nn, jcbb")));
    }

    #[test]
    fn serialised_with_a_kind_tag_and_validated_when_built() {
        let c: AssociatorConfig =
            serde_json::from_str(r#"{"kind": "jcbb", "node_budget": 5000}"#).expect("valid");
        assert_eq!(
            c,
            AssociatorConfig::Jcbb(JcbbConfig { node_budget: 5000, ..JcbbConfig::paper() })
        );
        let nn: AssociatorConfig =
            serde_json::from_str(r#"{"kind": "nn", "one_to_one": true}"#).expect("valid");
        assert_eq!(nn, AssociatorConfig::Nn(NnConfig::one_to_one()));
        let known: AssociatorConfig = serde_json::from_str(r#"{"kind": "known"}"#).expect("valid");
        assert_eq!(known, AssociatorConfig::Known);
        assert!(
            serde_json::from_str::<AssociatorConfig>(r#"{"kind": "jcbb", "budget": 1}"#).is_err()
        );
        let back: AssociatorConfig = serde_json::from_str(
            &serde_json::to_string(&AssociatorConfig::default()).expect("ser"),
        )
        .expect("de");
        assert_eq!(back, AssociatorConfig::default());
        let bad = AssociatorConfig::Jcbb(JcbbConfig { node_budget: 0, ..JcbbConfig::paper() });
        assert!(matches!(bad.build(), Err(AssociationError::Config { what: "node_budget", .. })));
    }
}
