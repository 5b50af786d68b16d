//! BERT's uncased WordPiece tokenizer, read from a `vocab.txt` (one token per line, id = line).
//!
//! Basic tokenization lower-cases, drops accents' combining marks and control characters,
//! and splits on whitespace and punctuation; WordPiece then splits each word greedily into the
//! longest vocabulary pieces (`##` marks a continuation), or `[UNK]` when it cannot.

use std::collections::HashMap;

/// Longest word WordPiece attempts; longer ones become `[UNK]` (as in BERT).
const MAX_WORD_CHARS: usize = 100;

/// A WordPiece vocabulary.
#[derive(Debug, Clone)]
pub struct WordPiece {
    ids: HashMap<String, u32>,
    cls: u32,
    sep: u32,
    unk: u32,
}

impl WordPiece {
    /// Builds the tokenizer from `vocab.txt` text. Errors if a special token is missing.
    pub fn from_vocab(text: &str) -> Result<Self, String> {
        let ids: HashMap<String, u32> = text.lines().enumerate().map(|(i, t)| (t.to_string(), i as u32)).collect();
        let get = |t: &str| ids.get(t).copied().ok_or_else(|| format!("vocabulary has no {t} token"));
        Ok(WordPiece { cls: get("[CLS]")?, sep: get("[SEP]")?, unk: get("[UNK]")?, ids })
    }

    /// Token ids of `text`, wrapped in `[CLS] … [SEP]`.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut out = vec![self.cls];
        for word in basic_tokens(text) {
            self.word_pieces(&word, &mut out);
        }
        out.push(self.sep);
        out
    }

    fn word_pieces(&self, word: &str, out: &mut Vec<u32>) {
        let chars: Vec<char> = word.chars().collect();
        if chars.len() > MAX_WORD_CHARS {
            out.push(self.unk);
            return;
        }
        let mut pieces = Vec::new();
        let mut start = 0;
        while start < chars.len() {
            let found = (start + 1..=chars.len()).rev().find_map(|end| {
                let piece: String = chars[start..end].iter().collect();
                let key = if start > 0 { format!("##{piece}") } else { piece };
                self.ids.get(&key).map(|&id| (id, end))
            });
            match found {
                Some((id, end)) => {
                    pieces.push(id);
                    start = end;
                }
                None => {
                    out.push(self.unk);
                    return;
                }
            }
        }
        out.extend(pieces);
    }
}

/// Lower-cased words and punctuation marks.
fn basic_tokens(text: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut cur = String::new();
    for ch in text.chars().flat_map(char::to_lowercase) {
        if is_combining_mark(ch) || (ch.is_control() && !ch.is_whitespace()) {
            continue;
        }
        if ch.is_whitespace() || is_punctuation(ch) {
            if !cur.is_empty() {
                words.push(std::mem::take(&mut cur));
            }
            if is_punctuation(ch) {
                words.push(ch.to_string());
            }
        } else {
            cur.push(ch);
        }
    }
    if !cur.is_empty() {
        words.push(cur);
    }
    words
}

/// BERT treats all ASCII non-alphanumeric symbols as punctuation, plus Unicode punctuation.
fn is_punctuation(ch: char) -> bool {
    ch.is_ascii_punctuation() || (!ch.is_ascii() && !ch.is_alphanumeric() && !ch.is_whitespace())
}

/// Combining diacritical marks (U+0300–U+036F): dropped, as BERT's accent stripping does
/// after NFD (precomposed letters such as `é` are kept as they are).
fn is_combining_mark(ch: char) -> bool {
    ('\u{300}'..='\u{36f}').contains(&ch)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vocab() -> WordPiece {
        let v = "[PAD]\n[UNK]\n[CLS]\n[SEP]\nlarge\nvehicle\noil\ntank\nhel\n##ico\n##pter\n-\nw\n/\nbox";
        WordPiece::from_vocab(v).unwrap()
    }

    #[test]
    fn words_split_into_longest_pieces() {
        let wp = vocab();
        assert_eq!(wp.encode("Large Vehicle"), vec![2, 4, 5, 3]);
        assert_eq!(wp.encode("helicopter"), vec![2, 8, 9, 10, 3]);
        assert_eq!(wp.encode("large-vehicle"), vec![2, 4, 11, 5, 3]);
        assert_eq!(wp.encode("w/box"), vec![2, 12, 13, 14, 3]);
        assert_eq!(wp.encode("oil  zeppelin"), vec![2, 6, 1, 3], "unknown word becomes [UNK]");
        assert_eq!(wp.encode(""), vec![2, 3]);
    }

    #[test]
    fn missing_special_tokens_are_an_error() {
        assert!(WordPiece::from_vocab("a\nb").is_err());
    }
}
