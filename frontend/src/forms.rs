//! Form fields read into API values: the scene form's optional workspace box. Pure, so the
//! messages an operator sees are covered by native tests.

use crossinstruct_core::domain::Workspace;

/// The six workspace inputs, in the order `min x, min y, min z, max x, max y, max z`.
pub const WORKSPACE_FIELDS: [&str; 6] = ["min x", "min y", "min z", "max x", "max y", "max z"];

/// Reads the workspace box from its six text fields (metres, robot frame): all empty means no
/// workspace; otherwise all six must be numbers with each min below its max.
pub fn parse_workspace(fields: [&str; 6]) -> Result<Option<Workspace>, String> {
    let filled = fields.iter().filter(|f| !f.trim().is_empty()).count();
    if filled == 0 {
        return Ok(None);
    }
    if filled < 6 {
        return Err(
            "Workspace: fill all six bounds (metres, robot frame) or leave them all empty.".into(),
        );
    }
    let mut values = [0.0; 6];
    for (i, f) in fields.iter().enumerate() {
        values[i] = f
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                format!(
                    "Workspace {}: {:?} is not a number of metres.",
                    WORKSPACE_FIELDS[i],
                    f.trim()
                )
            })?;
    }
    let workspace = Workspace {
        min: [values[0], values[1], values[2]],
        max: [values[3], values[4], values[5]],
    };
    for (axis, name) in ["x", "y", "z"].iter().enumerate() {
        if workspace.min[axis] >= workspace.max[axis] {
            return Err(format!(
                "Workspace {name}: min {} m must be below max {} m.",
                workspace.min[axis], workspace.max[axis]
            ));
        }
    }
    Ok(Some(workspace))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_fields_mean_no_workspace() {
        assert_eq!(parse_workspace(["", " ", "", "", "", ""]), Ok(None));
    }

    #[test]
    fn six_numbers_make_a_box() {
        let w = parse_workspace(["-0.5", "0.25", "0", "0.5", "1.05", " 0.55 "])
            .unwrap_or_default()
            .map(|w| (w.min, w.max));
        assert_eq!(w, Some(([-0.5, 0.25, 0.0], [0.5, 1.05, 0.55])));
    }

    #[test]
    fn bad_boxes_say_what_to_fix() {
        let partial = parse_workspace(["0", "", "", "", "", ""]).unwrap_err();
        assert!(partial.contains("all six"), "{partial}");
        let word = parse_workspace(["0", "0", "0", "one", "1", "1"]).unwrap_err();
        assert!(word.contains("max x") && word.contains("\"one\""), "{word}");
        let inverted = parse_workspace(["0", "1", "0", "1", "0.5", "1"]).unwrap_err();
        assert!(
            inverted.contains("Workspace y") && inverted.contains("below"),
            "{inverted}"
        );
        let nan = parse_workspace(["0", "0", "0", "1", "1", "NaN"]).unwrap_err();
        assert!(nan.contains("max z"), "{nan}");
    }
}
