//! The model's fields by name: the one table of keyword arguments that a binding
//! or a config sets a [`SnakeModel`] with, their types and the rule for the
//! default inertia. A binding converts its values to [`FieldValue`]s and leaves
//! every check to this module and to [`SnakeModel::validate`].

use crate::error::{Result, SnakeError};
use crate::model::params::{ActuatorKind, FrictionLaw, Model, SnakeModel};

/// A field value as a binding hands it over, before it is checked.
#[derive(Debug, Clone, PartialEq)]
pub enum FieldValue {
    /// A boolean (never a valid number).
    Bool(bool),
    /// An integer.
    Int(i64),
    /// An integer too large for 64 bits.
    BigInt,
    /// A real number.
    Float(f64),
    /// A string.
    Str(String),
    /// A sequence of numbers.
    List(Vec<f64>),
    /// Anything else, by its type name.
    Other(String),
}

impl FieldValue {
    fn type_name(&self) -> String {
        match self {
            FieldValue::Bool(_) => "bool".into(),
            FieldValue::Int(_) | FieldValue::BigInt => "int".into(),
            FieldValue::Float(_) => "float".into(),
            FieldValue::Str(_) => "str".into(),
            FieldValue::List(_) => "list".into(),
            FieldValue::Other(t) => t.clone(),
        }
    }

    fn number(&self, field: &str) -> Result<f64> {
        match self {
            FieldValue::Int(i) => Ok(*i as f64),
            FieldValue::Float(x) => Ok(*x),
            FieldValue::BigInt => Err(SnakeError::invalid(field, "an int beyond 64 bits", "a finite number")),
            other => Err(SnakeError::wrong_type(field, "a number", other.type_name())),
        }
    }

    fn list(self, field: &str) -> Result<Vec<f64>> {
        match self {
            FieldValue::List(v) => Ok(v),
            other => Err(SnakeError::wrong_type(
                field,
                "a sequence of numbers",
                other.type_name(),
            )),
        }
    }
}

/// Every field of a model, in the order of [`SnakeModel::to_fields`].
pub const FIELDS: [&str; 25] = [
    "n_links",
    "l1",
    "l2",
    "mass",
    "inertia",
    "gravity",
    "mu_t",
    "mu_n",
    "friction",
    "friction_eps",
    "actuator",
    "bending_stiffness",
    "tau1",
    "tau2",
    "kappa_max",
    "p_sat",
    "p_max",
    "segment_gain",
    "segment_offset",
    "segment_tau1_scale",
    "segment_tau2_scale",
    "segment_asymmetry",
    "segment_stiffness_scale",
    "link_friction_scale",
    "tail_drag",
];

impl SnakeModel {
    /// The inertia of one link taken as a slender rod of one pitch `2 l1 + l2`
    /// and mass `m`: `m (2 l1 + l2)^2 / 12`, kg m^2 (what a model built from
    /// fields gets unless its inertia is given).
    pub fn rod_inertia(&self) -> f64 {
        let pitch = 2.0 * self.l1 + self.l2;
        self.mass * pitch * pitch / 12.0
    }

    /// Sets field `name`; the error names it (an unknown name lists the fields).
    /// The value's range is checked by [`SnakeModel::validate`].
    pub fn set_field(&mut self, name: &str, v: FieldValue) -> Result<()> {
        let s = self;
        match name {
            "n_links" => {
                s.n_links = match v {
                    FieldValue::Int(n) if n >= 0 => usize::try_from(n).unwrap_or(usize::MAX),
                    FieldValue::Int(n) => return Err(SnakeError::invalid(name, n, "an integer in [2, 64]")),
                    FieldValue::BigInt => {
                        return Err(SnakeError::invalid(
                            name,
                            "an int beyond 64 bits",
                            "an integer in [2, 64]",
                        ))
                    }
                    other => return Err(SnakeError::wrong_type(name, "an int", other.type_name())),
                }
            }
            "l1" => s.l1 = v.number(name)?,
            "l2" => s.l2 = v.number(name)?,
            "mass" => s.mass = v.number(name)?,
            "inertia" => s.inertia = v.number(name)?,
            "gravity" => s.gravity = v.number(name)?,
            "mu_t" => s.mu_t = v.number(name)?,
            "mu_n" => s.mu_n = v.number(name)?,
            "friction" => {
                s.friction = match v {
                    FieldValue::Str(law) => FrictionLaw::parse(&law)?,
                    other => return Err(SnakeError::wrong_type(name, "a str", other.type_name())),
                }
            }
            "friction_eps" => s.friction_eps = v.number(name)?,
            "actuator" => {
                s.actuator.kind = match v {
                    FieldValue::Str(kind) => ActuatorKind::parse(&kind)?,
                    other => return Err(SnakeError::wrong_type(name, "a str", other.type_name())),
                }
            }
            "bending_stiffness" => s.actuator.bending_stiffness = v.number(name)?,
            "tau1" => s.actuator.tau1 = v.number(name)?,
            "tau2" => s.actuator.tau2 = v.number(name)?,
            "kappa_max" => s.actuator.kappa_max = v.number(name)?,
            "p_sat" => s.actuator.p_sat = v.number(name)?,
            "p_max" => s.actuator.p_max = v.number(name)?,
            "segment_gain" => s.segments.gain = v.list(name)?,
            "segment_offset" => s.segments.offset = v.list(name)?,
            "segment_tau1_scale" => s.segments.tau1_scale = v.list(name)?,
            "segment_tau2_scale" => s.segments.tau2_scale = v.list(name)?,
            "segment_asymmetry" => s.segments.asymmetry = v.list(name)?,
            "segment_stiffness_scale" => s.segments.stiffness_scale = v.list(name)?,
            "link_friction_scale" => s.link_friction_scale = v.list(name)?,
            "tail_drag" => s.tail_drag = v.number(name)?,
            other => {
                return Err(SnakeError::UnknownField {
                    owner: "SnakeModel".into(),
                    name: other.into(),
                    allowed: FIELDS.join(", "),
                })
            }
        }
        Ok(())
    }

    /// `base` with `fields` set, in order; with `rod_inertia` the inertia
    /// follows [`SnakeModel::rod_inertia`] unless a field sets it. Validated.
    pub fn with_fields(mut base: SnakeModel, fields: Vec<(String, FieldValue)>, rod_inertia: bool) -> Result<Self> {
        let mut inertia_given = false;
        for (name, v) in fields {
            inertia_given |= name == "inertia";
            base.set_field(&name, v)?;
        }
        if rod_inertia && !inertia_given {
            base.inertia = base.rod_inertia();
        }
        base.validate()?;
        Ok(base)
    }

    /// Every field with its value, in [`FIELDS`] order (`with_fields` of these
    /// rebuilds the model).
    pub fn to_fields(&self) -> Vec<(&'static str, FieldValue)> {
        use FieldValue::{Float, Int, List, Str};
        let s = self;
        let values = [
            Int(s.n_links as i64),
            Float(s.l1),
            Float(s.l2),
            Float(s.mass),
            Float(s.inertia),
            Float(s.gravity),
            Float(s.mu_t),
            Float(s.mu_n),
            Str(s.friction.name().into()),
            Float(s.friction_eps),
            Str(s.actuator.kind.name().into()),
            Float(s.actuator.bending_stiffness),
            Float(s.actuator.tau1),
            Float(s.actuator.tau2),
            Float(s.actuator.kappa_max),
            Float(s.actuator.p_sat),
            Float(s.actuator.p_max),
            List(s.segments.gain.clone()),
            List(s.segments.offset.clone()),
            List(s.segments.tau1_scale.clone()),
            List(s.segments.tau2_scale.clone()),
            List(s.segments.asymmetry.clone()),
            List(s.segments.stiffness_scale.clone()),
            List(s.link_friction_scale.clone()),
            Float(s.tail_drag),
        ];
        FIELDS.into_iter().zip(values).collect()
    }
}

/// Two models are equal when their parameters are.
impl PartialEq for Model {
    fn eq(&self, other: &Self) -> bool {
        self.spec() == other.spec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_round_trip_and_errors_name_the_field() {
        let m = SnakeModel::paper_robot();
        let fields = m.to_fields().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        assert_eq!(
            SnakeModel::with_fields(SnakeModel::paper_simulation(), fields, true).unwrap(),
            m
        );
        let mut soft = SnakeModel::paper_robot();
        soft.actuator.kind = ActuatorKind::Compliant;
        soft.actuator.bending_stiffness = 2e-3;
        soft.segments.stiffness_scale = vec![1.0, 0.9, 1.1, 1.2];
        let fields = soft.to_fields().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        assert_eq!(
            SnakeModel::with_fields(SnakeModel::paper_simulation(), fields, true).unwrap(),
            soft
        );
        let paper = SnakeModel::paper_simulation();
        let e = |name: &str, v: FieldValue| {
            SnakeModel::with_fields(paper.clone(), vec![(name.into(), v)], true)
                .unwrap_err()
                .to_string()
        };
        assert_eq!(e("mass", FieldValue::Bool(true)), "mass must be a number, got bool");
        assert!(e("n_links", FieldValue::BigInt).contains("`n_links`"));
        assert_eq!(
            e("n_links", FieldValue::Float(5.0)),
            "n_links must be an int, got float"
        );
        assert!(e("friction", FieldValue::Str("sticky".into())).contains("tanh"));
        assert!(e("actuator", FieldValue::Str("rigid".into())).contains("compliant"));
        assert_eq!(e("actuator", FieldValue::Int(1)), "actuator must be a str, got int");
        assert!(e("bending_stiffness", FieldValue::Float(0.0)).contains("`actuator.bending_stiffness`"));
        assert!(e("segment_gain", FieldValue::Float(1.0)).starts_with("segment_gain must be a sequence"));
        assert!(e("colour", FieldValue::Int(1)).contains("n_links, l1"));
        // the rod inertia follows the geometry unless given
        let long = SnakeModel::with_fields(paper.clone(), vec![("l2".into(), FieldValue::Float(0.05))], true).unwrap();
        assert_eq!(long.inertia, long.mass * 0.05 * 0.05 / 12.0);
        assert_eq!(paper.rod_inertia(), paper.inertia);
    }
}
