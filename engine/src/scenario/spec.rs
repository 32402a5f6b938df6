//! The scenario file as written: plain RON-deserialized `*Spec` structs, unchecked.
//!
//! Times are seconds (decimals), positions millimetres, speeds millimetres per second.
//! `validate` turns these into a checked [`Scenario`](super::Scenario).

use std::fmt;

use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;

use crate::reward::RewardSpec;

/// A whole scenario file.
#[derive(Clone, Debug, Deserialize)]
#[serde(rename = "Scenario", deny_unknown_fields)]
pub struct ScenarioSpec {
    pub name: String,
    #[serde(default)]
    pub description: Option<String>,
    pub stations: Vec<StationSpec>,
    pub robots: Vec<RobotSpec>,
    pub types: Vec<TypeSpec>,
    pub links: Vec<LinkSpec>,
    #[serde(default)]
    pub limits: LimitsSpec,
    #[serde(default)]
    pub reward: RewardSpec,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationSpec {
    pub name: String,
    pub kind: StationKindSpec,
    /// Position on the platform, millimetres.
    pub pos: (f64, f64),
    /// Processing time per workpiece type (machines only).
    #[serde(default)]
    pub process: OrderedMap<DistSpec>,
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum StationKindSpec {
    Source,
    Machine,
    Buffer { capacity: u32 },
    Sink,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub name: String,
    pub home: String,
    /// Millimetres per second.
    pub speed: f64,
    /// Seconds.
    pub pick: f64,
    /// Seconds.
    pub place: f64,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TypeSpec {
    pub name: String,
    pub source: String,
    pub quantity: u64,
    /// Seconds between releases; absent: all released at t = 0.
    #[serde(default)]
    pub interval: Option<f64>,
    pub route: Vec<StepSpec>,
    pub sink: String,
}

/// One process step: a machine, or a list of alternative machines.
#[derive(Clone, Debug)]
pub struct StepSpec(pub Vec<String>);

impl<'de> Deserialize<'de> for StepSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = StepSpec;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a machine name or a list of alternative machine names")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<StepSpec, E> {
                Ok(StepSpec(vec![v.to_owned()]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<StepSpec, A::Error> {
                let mut names = Vec::new();
                while let Some(n) = seq.next_element::<String>()? {
                    names.push(n);
                }
                Ok(StepSpec(names))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSpec {
    pub from: String,
    pub to: String,
    pub types: Vec<String>,
    pub robots: Vec<String>,
    /// Loaded travel time in seconds for every robot, overriding positions.
    #[serde(default)]
    pub duration: Option<f64>,
    /// Loaded travel time in seconds per robot, overriding `duration`.
    #[serde(default)]
    pub durations: OrderedMap<f64>,
}

/// A processing-time distribution in seconds.
#[derive(Clone, Copy, Debug, Deserialize)]
pub enum DistSpec {
    Fixed(f64),
    Uniform(f64, f64),
    Triangular(f64, f64, f64),
    Normal(f64, f64),
    Exponential(f64),
}

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSpec {
    /// Seconds of simulated time before the episode is truncated.
    #[serde(default)]
    pub time: Option<f64>,
    /// Decisions before the episode is truncated.
    #[serde(default)]
    pub decisions: Option<u64>,
}

/// A map from names to values that keeps the file's order and its duplicate keys, so that
/// validation can report them.
#[derive(Clone, Debug)]
pub struct OrderedMap<V>(pub Vec<(String, V)>);

impl<V> Default for OrderedMap<V> {
    fn default() -> Self {
        OrderedMap(Vec::new())
    }
}

impl<'de, V: Deserialize<'de>> Deserialize<'de> for OrderedMap<V> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct M<V>(std::marker::PhantomData<V>);
        impl<'de, V: Deserialize<'de>> Visitor<'de> for M<V> {
            type Value = OrderedMap<V>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a map from names to values, like {\"WP1\": ...}")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, V>()? {
                    out.push((k, v));
                }
                Ok(OrderedMap(out))
            }
        }
        d.deserialize_map(M(std::marker::PhantomData))
    }
}
