//! Two studies' best trials side by side: the one rule the server's `CompareStudies` and the CLI's
//! `studies compare` both report.

use crate::Trial;

/// Which of two studies has the lower best objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    /// The first.
    A,
    /// The second.
    B,
    /// Equal best objectives.
    Tie,
    /// Either study has no finite trial.
    Unknown,
}

impl Better {
    /// `"a"`, `"b"`, `"tie"`, or `""` when unknown (the wire's and the CLI's spelling).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::A => "a",
            Self::B => "b",
            Self::Tie => "tie",
            Self::Unknown => "",
        }
    }

    /// The verdict of two best objectives (lower is better).
    pub fn of(a: Option<f64>, b: Option<f64>) -> Self {
        match (a, b) {
            (Some(x), Some(y)) if x < y => Self::A,
            (Some(x), Some(y)) if y < x => Self::B,
            (Some(_), Some(_)) => Self::Tie,
            _ => Self::Unknown,
        }
    }
}

/// The comparison of two studies' best trials.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Every parameter name of either best trial (first seen first), with its value in each.
    pub params: Vec<(String, Option<f64>, Option<f64>)>,
    /// The best objectives.
    pub objectives: (Option<f64>, Option<f64>),
    /// b's best objective minus a's, when both have one.
    pub delta: Option<f64>,
    /// The lower best objective.
    pub better: Better,
}

/// Compares two best trials (`None`: the study has no finite trial).
pub fn compare(a: Option<&Trial>, b: Option<&Trial>) -> Comparison {
    let mut names: Vec<&str> = Vec::new();
    for t in a.iter().chain(b.iter()) {
        for (name, _) in &t.trial.params {
            if !names.contains(&name.as_str()) {
                names.push(name);
            }
        }
    }
    let value = |t: Option<&Trial>, name: &str| {
        t.and_then(|t| t.trial.params.iter().find(|p| p.0 == name).map(|p| p.1))
    };
    let objectives = (a.map(|t| t.trial.objective), b.map(|t| t.trial.objective));
    Comparison {
        params: names.iter().map(|&n| (n.to_owned(), value(a, n), value(b, n))).collect(),
        objectives,
        delta: objectives.0.zip(objectives.1).map(|(x, y)| y - x),
        better: Better::of(objectives.0, objectives.1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lower_best_objective_is_better() {
        assert_eq!(Better::of(Some(1.0), Some(2.0)).as_str(), "a");
        assert_eq!(Better::of(Some(2.0), Some(1.0)).as_str(), "b");
        assert_eq!(Better::of(Some(1.5), Some(1.5)).as_str(), "tie");
        assert_eq!(Better::of(None, Some(1.0)).as_str(), "");
    }
}
