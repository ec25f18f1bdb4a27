//! The editor's tools, their single-letter shortcuts, and the commands keys ask for.

/// The editor's tools and their single-letter shortcuts (the common convention).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Tool {
    Select,
    #[default]
    Pen,
    Arrow,
    Line,
    Ellipse,
    Text,
    Eraser,
}

impl Tool {
    pub const ALL: [Tool; 7] = [
        Tool::Select,
        Tool::Pen,
        Tool::Arrow,
        Tool::Line,
        Tool::Ellipse,
        Tool::Text,
        Tool::Eraser,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Tool::Select => "select",
            Tool::Pen => "pen",
            Tool::Arrow => "arrow",
            Tool::Line => "line",
            Tool::Ellipse => "ellipse",
            Tool::Text => "text",
            Tool::Eraser => "eraser",
        }
    }

    pub fn from_name(name: &str) -> Option<Tool> {
        Tool::ALL.into_iter().find(|t| t.name() == name)
    }

    pub fn shortcut(self) -> char {
        match self {
            Tool::Select => 'v',
            Tool::Pen => 'p',
            Tool::Arrow => 'a',
            Tool::Line => 'l',
            Tool::Ellipse => 'o',
            Tool::Text => 't',
            Tool::Eraser => 'e',
        }
    }
}

/// What a key press asks for, decoded from the key and its modifiers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Tool(Tool),
    Undo,
    Redo,
    DeleteSelection,
    Help,
    Cancel,
}

/// Maps a `KeyboardEvent.key` and modifiers to a command: V P A L O T E pick tools, Ctrl/⌘+Z
/// undoes, Ctrl/⌘+Shift+Z (or Ctrl+Y) redoes, Delete/Backspace deletes the selection, `?` opens
/// the help, Escape cancels the gesture in progress.
pub fn command_for_key(key: &str, ctrl: bool, shift: bool, alt: bool) -> Option<Command> {
    if alt {
        return None;
    }
    let lower = key.to_lowercase();
    if ctrl {
        return match lower.as_str() {
            "z" if shift => Some(Command::Redo),
            "z" => Some(Command::Undo),
            "y" => Some(Command::Redo),
            _ => None,
        };
    }
    match key {
        "Delete" | "Backspace" => return Some(Command::DeleteSelection),
        "?" => return Some(Command::Help),
        "Escape" => return Some(Command::Cancel),
        _ => {}
    }
    let mut chars = lower.chars();
    match (chars.next(), chars.next()) {
        (Some(c), None) => Tool::ALL
            .into_iter()
            .find(|t| t.shortcut() == c)
            .map(Command::Tool),
        _ => None,
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shortcuts_follow_the_common_convention() {
        let k = |key, ctrl, shift| command_for_key(key, ctrl, shift, false);
        assert_eq!(k("v", false, false), Some(Command::Tool(Tool::Select)));
        assert_eq!(k("P", false, true), Some(Command::Tool(Tool::Pen)));
        assert_eq!(k("a", false, false), Some(Command::Tool(Tool::Arrow)));
        assert_eq!(k("l", false, false), Some(Command::Tool(Tool::Line)));
        assert_eq!(k("o", false, false), Some(Command::Tool(Tool::Ellipse)));
        assert_eq!(k("t", false, false), Some(Command::Tool(Tool::Text)));
        assert_eq!(k("e", false, false), Some(Command::Tool(Tool::Eraser)));
        assert_eq!(k("z", true, false), Some(Command::Undo));
        assert_eq!(k("Z", true, true), Some(Command::Redo));
        assert_eq!(k("y", true, false), Some(Command::Redo));
        assert_eq!(k("Delete", false, false), Some(Command::DeleteSelection));
        assert_eq!(k("?", false, true), Some(Command::Help));
        assert_eq!(k("x", false, false), None);
        assert_eq!(k("p", true, false), None, "Ctrl+P is the browser's");
        assert_eq!(command_for_key("p", false, false, true), None);
        assert_eq!(k("Enter", false, false), None);
    }
}
