//! The words of a label, as the built-in reasoner reads them (DESIGN §2). A word decides what
//! happens *at* or *along* the stroke it is written by — the gripper closes or opens, the hand
//! pushes or presses, the motion repeats — and never the shape of the motion, which is the
//! drawn stroke's. A word the table does not know is not an error: its stroke is followed as
//! drawn, with the gripper unchanged, and the transcript says so.
//!
//! | words | read as |
//! |---|---|
//! | pick, grasp, grab, take, hold, lift, raise, carry | close the gripper on what is at the nearest end |
//! | place, put, drop, release, insert, stack, hang, set, let go, on, onto, into, in | open the gripper at the nearest end |
//! | push, slide, shove, sweep, move, drag, pull, open, turn, rotate, swing, wipe, roll | move what the stroke starts on along it |
//! | close, shut | the same, on past the arrow's end until what is closed stops it |
//! | press, click, tap, poke, button, "push button" | press along the arrow, past where it meets the surface |
//! | reach, go, goto, approach, touch, follow, pour | follow the stroke |
//! | "N×", "Nx", "repeat N", "N times", once, twice, thrice | do it N times |
//! | red, green, blue, yellow, orange, purple, pink, white, black, gray/grey, brown, cyan | colour of what is nearest |
//! | the, a, to, it, and, then, up, down, here, there, each, … | filler |

use serde::{Deserialize, Serialize};

/// What one word means for the stroke it belongs to.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "value")]
pub enum Meaning {
    /// Close the gripper on what is at the nearest end of the stroke.
    Grasp,
    /// Open the gripper at the nearest end of the stroke.
    Release,
    /// Move what the stroke starts on along the stroke (hold it, or push it from behind).
    Move,
    /// Move what the stroke starts on along it until it stops (a drawer or a window shut): on
    /// past the arrow's end.
    Shut,
    /// Press along the arrow, past where it meets the surface.
    Press,
    /// Follow the stroke (said explicitly: "reach", "go").
    Follow,
    /// Do the stroke's motion this many times.
    Repeat(usize),
    /// A colour name (gray for grey).
    Colour(String),
    /// A word that carries nothing for the motion.
    Filler,
    /// Not in the vocabulary: the stroke is followed as drawn.
    Unknown,
}

impl Meaning {
    /// How the transcript words it ("reach → follow the arrow").
    pub fn describe(&self) -> String {
        match self {
            Meaning::Grasp => "close the gripper on what is at the nearest end".into(),
            Meaning::Release => "open the gripper at the nearest end".into(),
            Meaning::Move => "move what the stroke starts on along it".into(),
            Meaning::Shut => "move what the stroke starts on along it until it stops".into(),
            Meaning::Press => "press along the arrow, past the surface it meets".into(),
            Meaning::Follow => "follow the arrow".into(),
            Meaning::Repeat(n) => format!("do it {n} times"),
            Meaning::Colour(c) => format!("the colour {c}"),
            Meaning::Filler => "filler".into(),
            Meaning::Unknown => "not in the vocabulary: follow the arrow as drawn".into(),
        }
    }
}

/// Colour names the reasoner reads.
pub const COLOURS: [&str; 13] = [
    "red", "green", "blue", "yellow", "orange", "purple", "pink", "white", "black", "gray", "grey",
    "brown", "cyan",
];

const FILLERS: [&str; 22] = [
    "the", "a", "an", "to", "it", "its", "and", "then", "up", "down", "here", "there", "times",
    "x", "each", "of", "this", "that", "from", "with", "at", "all",
];

/// One word of a label with how it was read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadWord {
    pub word: String,
    pub meaning: Meaning,
}

/// Reads a label's text, word by word. Multi-word phrases ("push button", "let go", "repeat 3",
/// "3 times") are read as one.
pub fn read_label(text: &str) -> Vec<ReadWord> {
    let lower = text.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| !(c.is_alphanumeric() || c == '×'))
        .filter(|w| !w.is_empty())
        .collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let next = words.get(i + 1).copied();
        let (meaning, used) = match (w, next) {
            ("push", Some("button")) => (Meaning::Press, 2),
            ("let", Some("go")) => (Meaning::Release, 2),
            ("go", Some("to")) => (Meaning::Follow, 2),
            ("repeat", Some(n)) if count(n).is_some() => {
                (Meaning::Repeat(count(n).unwrap_or(1)), 2)
            }
            (n, Some("times" | "x" | "×")) if n.parse::<usize>().is_ok() => {
                (Meaning::Repeat(n.parse().unwrap_or(1)), 2)
            }
            _ => (meaning_of(w), 1),
        };
        let word = words[i..i + used].join(" ");
        out.push(ReadWord {
            word,
            meaning: match meaning {
                Meaning::Repeat(n) => Meaning::Repeat(n.clamp(1, 20)),
                m => m,
            },
        });
        i += used;
    }
    out
}

fn count(w: &str) -> Option<usize> {
    match w {
        "once" => Some(1),
        "twice" => Some(2),
        "thrice" => Some(3),
        _ => w.parse().ok(),
    }
}

fn meaning_of(w: &str) -> Meaning {
    match w {
        "pick" | "grasp" | "grab" | "take" | "hold" | "lift" | "raise" | "carry" => Meaning::Grasp,
        "place" | "put" | "drop" | "release" | "insert" | "stack" | "hang" | "set" | "on"
        | "onto" | "into" | "in" => Meaning::Release,
        "push" | "slide" | "shove" | "sweep" | "move" | "drag" | "pull" | "open" | "turn"
        | "rotate" | "swing" | "wipe" | "roll" => Meaning::Move,
        "close" | "shut" => Meaning::Shut,
        "press" | "click" | "tap" | "poke" | "button" => Meaning::Press,
        "reach" | "go" | "goto" | "approach" | "touch" | "follow" | "pour" => Meaning::Follow,
        "once" | "twice" | "thrice" => Meaning::Repeat(count(w).unwrap_or(1)),
        "grey" => Meaning::Colour("gray".into()),
        c if COLOURS.contains(&c) => Meaning::Colour(c.into()),
        f if FILLERS.contains(&f) => Meaning::Filler,
        _ => {
            // "3x", "2×"
            let digits = w.trim_end_matches(['x', '×']);
            match digits.parse::<usize>() {
                Ok(n) if digits != w => Meaning::Repeat(n),
                _ => Meaning::Unknown,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meanings(text: &str) -> Vec<Meaning> {
        read_label(text).into_iter().map(|w| w.meaning).collect()
    }

    #[test]
    fn phrases_and_counts_are_read_as_one_word() {
        assert_eq!(
            meanings("push button 2x"),
            [Meaning::Press, Meaning::Repeat(2)]
        );
        assert_eq!(meanings("repeat 3"), [Meaning::Repeat(3)]);
        assert_eq!(
            meanings("saw 4 times"),
            [Meaning::Unknown, Meaning::Repeat(4)]
        );
        assert_eq!(meanings("3×"), [Meaning::Repeat(3)]);
        assert_eq!(meanings("let go"), [Meaning::Release]);
    }

    #[test]
    fn every_word_gets_a_reading_and_unknown_words_are_kept() {
        let words = read_label("Reach the GREY thing, then juggle");
        let got: Vec<(&str, &Meaning)> = words
            .iter()
            .map(|w| (w.word.as_str(), &w.meaning))
            .collect();
        assert_eq!(
            got,
            [
                ("reach", &Meaning::Follow),
                ("the", &Meaning::Filler),
                ("grey", &Meaning::Colour("gray".into())),
                ("thing", &Meaning::Unknown),
                ("then", &Meaning::Filler),
                ("juggle", &Meaning::Unknown),
            ]
        );
    }

    #[test]
    fn a_huge_count_is_capped() {
        assert_eq!(meanings("1000x"), [Meaning::Repeat(20)]);
    }
}
